// The DCC exports read back: .glb with our reader and the Khronos validator, the Maya script
// against a recording maya.cmds stand-in, the Blender script inside real Blender, rig.json.
#include "export_test_util.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/export_blender.hpp"
#include "superpose/io/export_common.hpp"
#include "superpose/io/export_gltf.hpp"
#include "superpose/io/export_maya.hpp"
#include "superpose/io/gltf_read.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>

namespace fs = std::filesystem;
using namespace superpose;
using nlohmann::json;

namespace {

// tests/ of the source tree (this file is tests/io/test_export.cpp; CMake compiles it by absolute path).
const std::string kTests = fs::path(__FILE__).parent_path().parent_path().string();

// A temporary folder removed at the end of the test (the exports are several MB each).
struct ScratchDir {
  explicit ScratchDir(const std::string& tag) : path(test::temp_dir(tag)) {}
  ~ScratchDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  ScratchDir(const ScratchDir&) = delete;
  ScratchDir& operator=(const ScratchDir&) = delete;
  std::string path;
};

Rig with_rule(Rig r, Rule rule) {
  r.rule = rule;
  return r;
}

// Max over cases of the largest vertex distance between `f(case)` and the rig's own evaluation.
template <class F>
double max_error(const Rig& rig, const std::vector<Activations>& cases, F&& f, bool correctives = true) {
  double e = 0;
  EvaluateOptions o;
  o.correctives = correctives;
  for (size_t i = 0; i < cases.size(); ++i) {
    const RowMatrix3d X = f(i);
    const RowMatrix3d R = evaluate(rig, cases[i], o);
    EXPECT_EQ(X.rows(), R.rows());
    if (X.rows() != R.rows()) return 1e300;
    e = std::max(e, (X - R).rowwise().norm().maxCoeff());
  }
  return e;
}

std::vector<std::string> all_names(const Rig& r) {
  std::vector<std::string> n;
  for (const auto& s : r.shapes) n.push_back(s.name);
  for (const auto& c : r.correctives) n.push_back(c.name());
  return n;
}

// Runs the validator; returns its report (the test fails on any error or warning).
json validate(const std::string& glb) {
  std::string out;
  const int st = test::run_command("node " + kTests + "/io/validate_gltf.mjs " + glb, &out, false);
  EXPECT_NE(st, 2) << "the glTF validator could not run (node missing, or `npm ci` not run in tests/tools):\n" << out;
  json report;
  try {
    report = json::parse(out);
  } catch (const json::exception&) {
    ADD_FAILURE() << "validator output is not JSON:\n" << out;
    return report;
  }
  EXPECT_EQ(st, 0) << out;
  EXPECT_EQ(report["issues"]["numErrors"].get<int>(), 0) << report["issues"].dump(1);
  EXPECT_EQ(report["issues"]["numWarnings"].get<int>(), 0) << report["issues"].dump(1);
  return report;
}

}  // namespace

// ------------------------------------------------------------------------------------ common
TEST(ExportCommon, SplitsUvSeamsAndKeepsTheMap) {
  const Rig r = test::synthetic_rig({"AU01_L"}, {}, true);
  const io::SplitVertices s = io::split_uv_seams(r.neutral);
  EXPECT_GT(static_cast<int>(s.vertex_map.size()), r.neutral.num_vertices());
  EXPECT_FALSE(s.identity());
  for (Eigen::Index f = 0; f < s.F.rows(); ++f)
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(s.vertex_map[static_cast<size_t>(s.F(f, k))], r.neutral.F(f, k));
      EXPECT_EQ(s.uv.row(s.F(f, k)), r.neutral.UV.row(r.neutral.FUV(f, k)));
    }
  const Rig q = test::synthetic_rig({"AU01_L"}, {}, false);
  EXPECT_TRUE(io::split_uv_seams(q.neutral).identity());
}

TEST(ExportCommon, CentreIsWholeUnitsNearTheBoxCentre) {
  const Rig r = test::synthetic_rig({"AU01_L"}, {}, false);
  const Eigen::Vector3d c = io::export_centre(r);
  EXPECT_EQ(c, c.array().round().matrix());
  EXPECT_LT((c - 0.5 * (r.neutral.V.colwise().minCoeff() + r.neutral.V.colwise().maxCoeff()).transpose()).norm(), 1.0);
}

TEST(ExportCommon, RefusesTargetsOfAnotherTopology) {
  Rig r = test::synthetic_rig({"AU01_L", "AU01_R"}, {{"AU01_L", "AU01_R"}}, false);
  r.shapes[1].delta.conservativeResize(r.shapes[1].delta.rows() - 5, 3);
  for (int fmt = 0; fmt < 3; ++fmt) {
    try {
      if (fmt == 0) io::gltf_bytes(r);
      if (fmt == 1) io::maya_script(r);
      if (fmt == 2) io::blender_script(r);
      ADD_FAILURE() << "format " << fmt << " exported a rig with a target of another topology";
    } catch (const InvalidInputError& e) {
      const std::string m = e.what();
      EXPECT_NE(m.find("AU01_R"), std::string::npos) << m;
      EXPECT_NE(m.find("topology"), std::string::npos) << m;
      EXPECT_NE(m.find("139"), std::string::npos) << m;  // 144 - 5 vertices
    }
  }
  Rig c = test::synthetic_rig({"AU01_L", "AU01_R"}, {{"AU01_L", "AU01_R"}}, false);
  c.correctives[0].delta.resize(3, 3);
  EXPECT_THROW(io::gltf_bytes(c), InvalidInputError);
  Rig u = test::synthetic_rig({"AU01_L"}, {}, false);
  u.units = "furlong";
  EXPECT_THROW(io::gltf_bytes(u), InvalidInputError);
}

// ------------------------------------------------------------------------------------- glTF
TEST(ExportGltf, DemoRoundTripMatchesEvaluateForEveryRule) {
  const Rig& rig = test::demo_gt_rig();
  const auto cases = test::demo_cases(rig);
  for (Rule rule : {Rule::product, Rule::hierarchical, Rule::min}) {
    const Rig r = with_rule(rig, rule);
    const io::GltfMesh g = io::parse_glb(io::gltf_bytes(r), "demo.glb");
    EXPECT_EQ(g.target_names, all_names(r));
    EXPECT_EQ(g.position_deltas.size(), 36u);
    EXPECT_EQ(g.extras["superpose"]["rule"], to_string(rule));
    const double e = max_error(r, cases, [&](size_t i) { return io::evaluate_glb(g, cases[i]); });
    const double e0 = max_error(r, cases, [&](size_t i) { return io::evaluate_glb(g, cases[i], false); }, false);
    std::printf("glb round trip, rule %s: max error %.3g mm (pure sum %.3g mm) over %zu cases\n", to_string(rule).c_str(), e, e0,
                cases.size());
    EXPECT_LT(e, 1e-3);
    EXPECT_LT(e0, 1e-3);
  }
}

TEST(ExportGltf, RulesReallyDifferAtFractionalWeights) {
  // Guards the round trip above: if the rule did not matter the test could not catch a wrong driver.
  const Rig& rig = test::demo_gt_rig();
  const io::GltfMesh g = io::parse_glb(io::gltf_bytes(with_rule(rig, Rule::min)), "min.glb");
  const auto cases = test::demo_cases(rig);
  const double e = max_error(with_rule(rig, Rule::product), cases, [&](size_t i) { return io::evaluate_glb(g, cases[i]); });
  EXPECT_GT(e, 0.01);
}

TEST(ExportGltf, DemoPassesTheKhronosValidator) {
  const ScratchDir scratch("glb");
  const std::string& d = scratch.path;
  const Rig& rig = test::demo_gt_rig();
  io::write_gltf(d + "/demo.glb", with_rule(rig, Rule::hierarchical));
  const json rep = validate(d + "/demo.glb");
  std::printf("validator: %d errors, %d warnings, %d infos, %d hints\n", rep["issues"].value("numErrors", -1),
              rep["issues"].value("numWarnings", -1), rep["issues"].value("numInfos", -1), rep["issues"].value("numHints", -1));
}

TEST(ExportGltf, ViewerCopyWithoutTargetNormalsValidatesAndKeepsEverythingElse) {
  // GltfExportOptions::target_normals = false (superpose view's copy: the page computes the normals
  // of the evaluated mesh): the neutral keeps its NORMAL, the targets carry POSITION only, the
  // positions and extras are those of the full file, and it is about half the size.
  const Rig r = with_rule(test::demo_gt_rig(), Rule::hierarchical);
  io::GltfExportOptions lean;
  lean.target_normals = false;
  const std::string full_bytes = io::gltf_bytes(r), lean_bytes = io::gltf_bytes(r, lean);
  const ScratchDir scratch("glblean");
  io::write_text_atomic(scratch.path + "/lean.glb", lean_bytes);
  validate(scratch.path + "/lean.glb");
  const io::GltfMesh full = io::parse_glb(full_bytes, "full.glb"), g = io::parse_glb(lean_bytes, "lean.glb");
  for (const json& t : g.document["meshes"][0]["primitives"][0]["targets"]) {
    EXPECT_TRUE(t.contains("POSITION"));
    EXPECT_FALSE(t.contains("NORMAL"));
  }
  EXPECT_TRUE(g.document["meshes"][0]["primitives"][0]["attributes"].contains("NORMAL"));
  EXPECT_EQ(g.N, full.N);
  EXPECT_EQ(g.V, full.V);
  ASSERT_EQ(g.position_deltas.size(), full.position_deltas.size());
  for (size_t k = 0; k < g.position_deltas.size(); ++k) EXPECT_EQ(g.position_deltas[k], full.position_deltas[k]) << k;
  EXPECT_EQ(g.extras, full.extras);
  std::printf("glb without target normals: %zu bytes (full %zu)\n", lean_bytes.size(), full_bytes.size());
  EXPECT_LT(lean_bytes.size(), full_bytes.size() * 6 / 10);
  const auto cases = test::demo_cases(r);
  EXPECT_LT(max_error(r, cases, [&](size_t i) { return io::evaluate_glb(g, cases[i]); }), 1e-3);
}

TEST(ExportGltf, CaptureAnimationValidatesAndKeysTheDrivenWeights) {
  const Rig r = with_rule(test::demo_gt_rig(), Rule::hierarchical);
  const auto cases = test::demo_cases(r, 0);
  io::GltfExportOptions o;
  for (size_t i = 0; i < cases.size(); ++i) o.animation.push_back({"case" + std::to_string(i), cases[i]});
  const ScratchDir scratch("glbanim");
  const std::string& d = scratch.path;
  io::write_gltf(d + "/anim.glb", r, o);
  validate(d + "/anim.glb");
  const io::GltfMesh g = io::read_glb(d + "/anim.glb");
  const json& an = g.document["animations"][0];
  EXPECT_EQ(an["channels"][0]["target"]["path"], "weights");
  EXPECT_EQ(an["extras"]["keyframes"].size(), cases.size());
  // Keyframe 20 (AU01_L+AU01_R at 1, 1) scaled: keyframe 20 + 36 has both at 0.6; the corrective is keyed at 0.36.
  const int out = an["samplers"][0]["output"].get<int>();
  const json& acc = g.document["accessors"][static_cast<size_t>(out)];
  EXPECT_EQ(acc["count"].get<size_t>(), cases.size() * 36);
  const json& bv = g.document["bufferViews"][acc["bufferView"].get<size_t>()];
  const std::string bytes = io::read_file(d + "/anim.glb");
  uint32_t jl;
  std::memcpy(&jl, bytes.data() + 12, 4);
  const size_t bin = 20 + jl + 8 + bv["byteOffset"].get<size_t>();
  const size_t key = 36 + 20, target = static_cast<size_t>(r.shapes.size()) + static_cast<size_t>(r.corrective_index({"AU01_L", "AU01_R"}));
  float v;
  std::memcpy(&v, bytes.data() + bin + 4 * (key * 36 + target), 4);
  EXPECT_EQ(cases[key].size(), 2u);
  EXPECT_NEAR(v, 0.36, 1e-6);
}

TEST(ExportGltf, TheValidatorCheckCatchesABrokenFile) {
  // The same check on a file whose POSITION max is wrong must fail: the validator really looks.
  const Rig r = test::synthetic_rig({"AU01_L"}, {}, false);
  const std::string b = io::gltf_bytes(r);
  uint32_t jl;
  std::memcpy(&jl, b.data() + 12, 4);
  json doc = json::parse(b.substr(20, jl));
  doc["accessors"][0]["max"][0] = doc["accessors"][0]["max"][0].get<double>() + 1.0;
  std::string js = doc.dump();
  while (js.size() % 4) js.push_back(' ');
  std::string out = b.substr(0, 12);
  const uint32_t n = static_cast<uint32_t>(js.size()), total = static_cast<uint32_t>(12 + 8 + js.size() + (b.size() - 20 - jl));
  out.append(b.data() + 16, 4);
  std::memcpy(&out[8], &total, 4);
  out.insert(12, reinterpret_cast<const char*>(&n), 4);
  out += js;
  out += b.substr(20 + jl);
  const ScratchDir scratch("glbbad");
  const std::string& d = scratch.path;
  io::write_text_atomic(d + "/bad.glb", out);
  EXPECT_NO_THROW(io::read_glb(d + "/bad.glb"));  // well-formed GLB, wrong bounds
  std::string rep;
  EXPECT_EQ(test::run_command("node " + kTests + "/io/validate_gltf.mjs " + d + "/bad.glb", &rep, false), 1);
  EXPECT_GT(json::parse(rep)["issues"]["numErrors"].get<int>(), 0);
  EXPECT_NE(rep.find("ACCESSOR_MAX_MISMATCH"), std::string::npos) << rep;
}

TEST(ExportGltf, SyntheticWithUvsSparseTargetsAndNoCorrectivesValidates) {
  const ScratchDir scratch("glbuv");
  const std::string& d = scratch.path;
  const Rig r = test::synthetic_rig({"AU01_L", "AU01_R", "AU12_L"}, {}, true);
  io::write_gltf(d + "/uv.glb", r);
  validate(d + "/uv.glb");
  const io::GltfMesh g = io::read_glb(d + "/uv.glb");
  EXPECT_EQ(g.UV.rows(), g.V.rows());
  EXPECT_GT(g.V.rows(), r.neutral.num_vertices());  // split at the seam
  EXPECT_TRUE(g.extras["superpose"].contains("vertex_map"));
  EXPECT_EQ(g.extras["superpose"]["correctives"].size(), 0u);
  // Bumps touch few vertices: their targets are sparse.
  const json& acc = g.document["accessors"];
  const int pos0 = g.document["meshes"][0]["primitives"][0]["targets"][0]["POSITION"].get<int>();
  EXPECT_TRUE(acc[static_cast<size_t>(pos0)].contains("sparse"));
  EXPECT_FALSE(acc[static_cast<size_t>(pos0)].contains("bufferView"));
  const std::vector<Activations> cases{{{"AU01_L", 0.5}, {"AU12_L", 1.0}}, {{"AU01_R", 0.25}}};
  EXPECT_LT(max_error(r, cases, [&](size_t i) { return io::evaluate_glb(g, cases[i]); }), 1e-3);
  // Normals are unit length; the neutral keeps its place through the node translation.
  EXPECT_LT((g.N.rowwise().norm().array() - 1.0).abs().maxCoeff(), 1e-6);
  EXPECT_GT(g.document["nodes"][0]["translation"][2].get<double>(), 1.5);
}

TEST(ExportGltf, SyntheticProductAndMinRulesValidateAndRoundTrip) {
  const ScratchDir scratch("glbrules");
  const std::string& d = scratch.path;
  for (Rule rule : {Rule::product, Rule::min, Rule::hierarchical}) {
    const Rig r = test::synthetic_rig({"A", "B", "C"}, {{"A", "B"}, {"B", "C"}, {"A", "B", "C"}}, false, rule, 40);
    io::write_gltf(d + "/r.glb", r);
    validate(d + "/r.glb");
    const io::GltfMesh g = io::read_glb(d + "/r.glb");
    const std::vector<Activations> cases{{{"A", 0.3}, {"B", 0.8}, {"C", 0.5}}, {{"A", 1.0}, {"B", 1.0}}};
    EXPECT_LT(max_error(r, cases, [&](size_t i) { return io::evaluate_glb(g, cases[i]); }), 1e-3) << to_string(rule);
    if (rule == Rule::hierarchical) {  // A+B+C is driven by two parts, one of them a corrective
      const auto& drv = g.extras["superpose"]["correctives"][2]["driver"]["inputs"];
      ASSERT_EQ(drv.size(), 2u);
      EXPECT_TRUE(drv[0].contains("corrective") || drv[1].contains("corrective"));
    }
  }
}

TEST(GltfRead, RejectsBrokenFiles) {
  const Rig r = test::synthetic_rig({"AU01_L"}, {}, false);
  const std::string b = io::gltf_bytes(r);
  EXPECT_THROW(io::parse_glb(b.substr(0, 10), "short.glb"), IoError);
  std::string bad = b;
  bad[0] = 'x';
  try {
    io::parse_glb(bad, "magic.glb");
    ADD_FAILURE();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("magic.glb: bad magic"), std::string::npos);
  }
  EXPECT_THROW(io::parse_glb(b.substr(0, b.size() - 8), "truncated.glb"), IoError);
  std::string ver = b;
  ver[4] = 1;
  EXPECT_THROW(io::parse_glb(ver, "v1.glb"), IoError);
  EXPECT_THROW(io::read_glb("/nonexistent/x.glb"), IoError);
}

// ------------------------------------------------------------------------------------- Maya
namespace {
struct MayaRun {
  std::vector<RowMatrix3d> positions;
  json summary;
};
MayaRun run_maya(const Rig& r, const std::vector<Activations>& cases, const std::string& tag) {
  const ScratchDir scratch(tag);
  const std::string& d = scratch.path;
  io::write_maya_script(d + "/rig.py", r);
  test::write_cases(d + "/cases.json", cases);
  std::string out;
  // Debian's python3 (scripts/packages.txt installs numpy for it), not whatever python3 is first on PATH.
  const std::string py = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  const int st = test::run_command(py + " " + kTests + "/io/maya_standin/run_rig.py " + d + "/rig.py " + d + "/cases.json " + d +
                                       "/out.bin",
                                   &out, false);
  MayaRun m;
  EXPECT_EQ(st, 0) << out;
  if (st != 0) return m;
  m.summary = json::parse(out);
  m.positions = test::read_f64_cases(d + "/out.bin", cases.size(), r.neutral.V.rows());
  return m;
}
}  // namespace

// The demo under the hierarchical rule (multiplyDivide and combinationShape multiply) and the min
// rule (lowest weighting); the product rule on a synthetic rig below (each run imports 37 OBJs).
TEST(ExportMaya, DemoGraphEvaluatesLikeSuperposeForHierarchicalAndMin) {
  const Rig& rig = test::demo_gt_rig();
  const auto cases = test::demo_cases(rig, 2);
  for (Rule rule : {Rule::hierarchical, Rule::min}) {
    const Rig r = with_rule(rig, rule);
    const MayaRun m = run_maya(r, cases, "maya");
    ASSERT_EQ(m.positions.size(), cases.size());
    const double e = max_error(r, cases, [&](size_t i) { return m.positions[i]; });
    std::printf("maya stand-in graph, rule %s: max error %.3g mm\n", to_string(rule).c_str(), e);
    EXPECT_LT(e, 1e-6);
    const json& t = m.summary["node_types"];
    EXPECT_EQ(t.value("blendShape", 0), 1);
    if (rule == Rule::hierarchical) {  // two-part drivers by multiplyDivide, the rest (no smaller part) by combinationShape
      int pairs = 0;
      for (const auto& d : r.plan().drivers) pairs += d.inputs.size() == 2 ? 1 : 0;
      EXPECT_GT(pairs, 8);
      EXPECT_EQ(t.value("multiplyDivide", 0), pairs);
      EXPECT_EQ(t.value("combinationShape", 0), 16 - pairs);
    } else {
      EXPECT_EQ(t.value("combinationShape", 0), 16);
    }
    EXPECT_EQ(m.summary["targets"].size(), 36u);
    EXPECT_EQ(m.summary["unit"], "mm");
  }
}

TEST(ExportMaya, EscapesNamesDeterministicallyAndKeepsTheOriginals) {
  EXPECT_EQ(io::maya_name("AU01_L+AU01_R"), "AU01_L__AU01_R");
  EXPECT_EQ(io::maya_name("12up"), "n12up");
  EXPECT_EQ(io::maya_name("brow-L"), "brow_x2D_L");
  EXPECT_EQ(io::maya_name("weight"), "t_weight");
  EXPECT_EQ(io::maya_name(""), "n");
  EXPECT_EQ(io::maya_names({"a-b", "a_x2D_b"}), (std::vector<std::string>{"a_x2D_b", "a_x2D_b_2"}));
  const Rig r = test::synthetic_rig({"12up", "brow-L", "weight", "AU01 R"}, {{"12up", "brow-L"}, {"brow-L", "weight", "AU01 R"}},
                                    false, Rule::hierarchical);
  const std::vector<Activations> cases{{{"12up", 0.4}, {"brow-L", 0.9}, {"weight", 0.7}, {"AU01 R", 0.5}}};
  const MayaRun m = run_maya(r, cases, "mayaesc");
  ASSERT_EQ(m.positions.size(), 1u);
  EXPECT_LT(max_error(r, cases, [&](size_t i) { return m.positions[i]; }), 1e-6);
  EXPECT_EQ(m.summary["names"]["n12up__brow_x2D_L"], "12up+brow-L");
  EXPECT_EQ(m.summary["names"]["t_weight"], "weight");
  EXPECT_EQ(m.summary["names"]["AU01_x20_R"], "AU01 R");
}

TEST(ExportMaya, ProductRuleByCombinationShapeMultiply) {
  const Rig r = test::synthetic_rig({"A", "B", "C"}, {{"A", "B"}, {"B", "C"}, {"A", "B", "C"}}, true, Rule::product, 30);
  const std::vector<Activations> cases{{{"A", 0.3}, {"B", 0.8}, {"C", 0.5}}, {{"A", 1.0}, {"B", 0.5}}, {{"C", 1.0}}};
  const MayaRun m = run_maya(r, cases, "mayaprod");
  ASSERT_EQ(m.positions.size(), cases.size());
  EXPECT_LT(max_error(r, cases, [&](size_t i) { return m.positions[i]; }), 1e-6);
  EXPECT_EQ(m.summary["node_types"].value("combinationShape", 0), 3);
  EXPECT_EQ(m.summary["node_types"].value("multiplyDivide", 0), 0);
  EXPECT_EQ(m.summary["connections"], 2 + 2 + 3 + 3);  // inputs plus one output each
}

TEST(ExportMaya, RigWithoutCorrectives) {
  const Rig r = test::synthetic_rig({"AU01_L", "AU02_L"}, {}, true);
  const std::vector<Activations> cases{{{"AU01_L", 0.3}, {"AU02_L", 1.0}}};
  const MayaRun m = run_maya(r, cases, "maya0");
  ASSERT_EQ(m.positions.size(), 1u);
  EXPECT_LT(max_error(r, cases, [&](size_t i) { return m.positions[i]; }), 1e-6);
  EXPECT_EQ(m.summary["connections"], 0);
}

// The way back from a sculpt: the script's write_rig_folder, driven through the stand-in by
// maya_standin/sculpt_rig.py (arguments after the script). Returns its summary (null on failure).
namespace {
json run_maya_sculpt(const std::string& args) {
  const std::string py = fs::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  std::string out;
  const int st = test::run_command(py + " " + kTests + "/io/maya_standin/sculpt_rig.py " + args, &out, false);
  EXPECT_EQ(st, 0) << out;
  if (st != 0) return json();
  try {
    return json::parse(out);
  } catch (const json::exception&) {
    ADD_FAILURE() << "sculpt_rig.py output is not JSON:\n" << out;
    return json();
  }
}

// Largest coordinate difference between `back`'s neutral and shapes and `r`'s, with shape `sculpted`
// expected at `scale` times its delta: {neutral, the sculpted shape, every other shape}.
std::array<double, 3> shapes_error(const Rig& r, const Rig& back, const std::string& sculpted, double scale) {
  std::array<double, 3> e{(back.neutral.V - r.neutral.V).cwiseAbs().maxCoeff(), 0.0, 0.0};
  for (const auto& s : r.shapes) {
    const int k = back.shape_index(s.name);
    EXPECT_GE(k, 0) << s.name;
    if (k < 0) return {1e300, 1e300, 1e300};
    const RowMatrix3d& got = back.shapes[static_cast<size_t>(k)].delta;
    if (s.name == sculpted) e[1] = (got - scale * s.delta).cwiseAbs().maxCoeff();
    else e[2] = std::max(e[2], (got - s.delta).cwiseAbs().maxCoeff());
  }
  return e;
}

// The script carries float64 and its OBJs the shortest digits that read back to the same double
// (Python's repr): what is left is the rounding of adding the centre back and of the stand-in's
// target minus base, a few ulps of coordinates up to ~2000 mm (an ulp there is 2.3e-13 mm). Six
// significant digits would lose ~1e-3 mm, float32 anywhere ~1e-4 mm.
constexpr double kFloat64Mm = 1e-10;
}  // namespace

// On the ict-demo rig (hierarchical: multiplyDivide and combinationShape drivers), moved by a third
// of a millimetre so every coordinate has all its digits: the user has a
// combination on (correctives firing), the envelope at a half and the linear unit at cm; AU01_L's
// target is sculpted to four fifths of its deltas (as sculpting the target in the Shape Editor
// does), the script is run again (it must not build a second rig) and write_rig_folder writes the
// folder. Read back by read_rig: the sculpt is neutral + 0.8 delta, the neutral and every other shape
// the rig's, to float64 rounding; every weight, the envelope and the unit are the user's again; no
// temporary file is left.
TEST(ExportMaya, ASculptedTargetGoesBackAsARigFolderForShapesFrom) {
  const ScratchDir scratch("maya-sculpt");
  const std::string& d = scratch.path;
  // ict-demo's positions have four decimals, which a writer keeping 9 digits would keep as well:
  // moved by a third of a millimetre, every coordinate has all of float64's digits.
  Rig r = with_rule(test::demo_gt_rig(), Rule::hierarchical);
  r.neutral.V.array() += 1.0 / 3.0;
  io::write_maya_script(d + "/rig.py", r);
  json user = Activations{{"AU01_L", 0.5}, {"AU01_R", 0.7}, {"AU12_L", 0.3}};
  user["envelope"] = 0.5;
  io::write_text_atomic(d + "/weights.json", user.dump());
  const auto t0 = std::chrono::steady_clock::now();
  const json s = run_maya_sculpt("sculpt " + d + "/rig.py " + d + "/sculpted AU01_L 0.8 " + d + "/weights.json");
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(s.is_object());
  EXPECT_EQ(s["written"].get<size_t>(), r.shapes.size());
  EXPECT_EQ(s["rerun_nodes"], s["nodes"]);  // run again, the script built nothing and said why
  EXPECT_NE(s["rerun_said"].get<std::string>().find("superpose_rig is already in this scene"), std::string::npos) << s["rerun_said"];
  EXPECT_EQ(s["after"], s["before"]);
  EXPECT_EQ(s["before"]["AU01_L"], 0.5);
  EXPECT_EQ(s["before"]["envelope"], 0.5);
  EXPECT_NEAR(s["before"]["AU01_L+AU01_R"].get<double>(), 0.35, 1e-12);  // driven, and on
  EXPECT_EQ(s["unit"], "cm");
  // What write_rig_folder used (the stand-in has each with Maya's flags, unknown flags are errors).
  EXPECT_EQ(s["commands"].get<std::vector<std::string>>(),
            (std::vector<std::string>{"currentUnit", "getAttr", "listConnections", "ls", "objExists", "setAttr", "xform"}));

  const Rig back = io::read_rig(d + "/sculpted");
  ASSERT_EQ(back.neutral.V.rows(), r.neutral.V.rows());
  EXPECT_EQ(back.neutral.F, r.neutral.F);
  EXPECT_TRUE(back.correctives.empty());
  ASSERT_EQ(back.shapes.size(), r.shapes.size());
  const auto e = shapes_error(r, back, "AU01_L", 0.8);
  std::printf("shapes back from Maya (stand-in, %.1f s): neutral within %.2g mm, the sculpt %.2g, the others %.2g\n", secs, e[0],
              e[1], e[2]);
  EXPECT_LT(e[0], kFloat64Mm);
  EXPECT_LT(e[1], kFloat64Mm);
  EXPECT_LT(e[2], kFloat64Mm);
  // The sculpt is there to be seen: the unsculpted shape would be off by a fifth of AU01_L's motion.
  EXPECT_GT(shapes_error(r, back, "AU01_L", 1.0)[1], 0.2);
  for (const auto& f : fs::recursive_directory_iterator(d + "/sculpted"))
    EXPECT_TRUE(f.is_directory() || f.path().extension() == ".obj") << f.path();  // no temporary left
}

// Two actors' rigs of the same mesh name in one scene: the second script builds its rig beside the
// first (Maya makes the names unique) instead of taking the first for its own; run again, neither
// script builds anything; write_rig_folder needs mesh= then, and with it reads the second rig.
TEST(ExportMaya, ASecondActorsRigOfTheSameNameIsBuiltBesideTheFirst) {
  const ScratchDir scratch("maya-two");
  const std::string& d = scratch.path;
  const Rig first = with_rule(test::demo_gt_rig(), Rule::hierarchical);
  const Rig second = test::synthetic_rig({"A", "B", "C"}, {{"A", "B"}}, true, Rule::product, 20);
  io::write_maya_script(d + "/first.py", first);
  io::write_maya_script(d + "/second.py", second);
  const json s = run_maya_sculpt("two " + d + "/first.py " + d + "/second.py " + d);
  ASSERT_TRUE(s.is_object());
  EXPECT_GT(s["nodes_two"].get<int>(), s["nodes_one"].get<int>());  // the second rig was built
  EXPECT_EQ(s["rerun_nodes"], s["nodes_two"]);                       // and neither again
  EXPECT_EQ(s["meshes"], json::array({"superpose_rig", "superpose_rig1"}));
  const std::string said = s["rerun_said"].get<std::string>();
  EXPECT_NE(said.find("superpose_rig is already in this scene"), std::string::npos) << said;
  EXPECT_NE(said.find("superpose_rig1 is already in this scene"), std::string::npos) << said;
  const std::string ambiguous = s["ambiguous"].is_string() ? s["ambiguous"].get<std::string>() : "(no error)";
  EXPECT_NE(ambiguous.find("2 superpose rigs in this scene"), std::string::npos) << ambiguous;
  EXPECT_EQ(s["written"], 3);
  const Rig back = io::read_rig(d + "/second");
  const auto e = shapes_error(second, back, "", 1.0);
  EXPECT_LT(std::max(e[0], e[2]), kFloat64Mm);
}

// Where it must refuse, on a synthetic rig with UVs: no rig in the scene (the error names what it
// looked for); a corrective whose driver was rewired so it moves at one muscle's setting (the
// shape read would not be the muscle's: refused, nothing written, the weights set back); a
// muscle weight driven by the user's own node (it cannot be set). Before the faults, a clean
// write-back reads back with the template's UVs.
TEST(ExportMaya, WriteBackRefusesWhatItCannotReadFaithfully) {
  const ScratchDir scratch("maya-sculpt-bad");
  const std::string& d = scratch.path;
  const Rig r = test::synthetic_rig({"A", "B", "C"}, {{"A", "B"}}, true, Rule::product, 20);
  io::write_maya_script(d + "/rig.py", r);
  const json s = run_maya_sculpt("faults " + d + "/rig.py " + d);
  ASSERT_TRUE(s.is_object());
  const std::string none = s["no_rig"].is_string() ? s["no_rig"].get<std::string>() : "(no error)";
  EXPECT_NE(none.find("no superpose rig in this scene"), std::string::npos) << none;
  EXPECT_NE(none.find("network node"), std::string::npos) << none;
  EXPECT_NE(none.find("superposeRig"), std::string::npos) << none;
  const std::string named = s["no_rig_named"].is_string() ? s["no_rig_named"].get<std::string>() : "(no error)";
  EXPECT_NE(named.find("'superpose_rig_info'"), std::string::npos) << named;
  EXPECT_FALSE(s["none_created"].get<bool>());

  EXPECT_EQ(s["clean"], 3);
  const Rig back = io::read_rig(d + "/clean");
  const auto e = shapes_error(r, back, "", 1.0);
  EXPECT_LT(std::max(e[0], e[2]), kFloat64Mm);
  ASSERT_TRUE(back.neutral.has_uvs());
  EXPECT_EQ(back.neutral.F, r.neutral.F);
  double uv = 0;
  for (Eigen::Index f = 0; f < r.neutral.F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      uv = std::max(uv, (back.neutral.UV.row(back.neutral.FUV(f, k)) - r.neutral.UV.row(r.neutral.FUV(f, k))).cwiseAbs().maxCoeff());
  EXPECT_EQ(uv, 0.0);

  const std::string rewired = s["rewired"].is_string() ? s["rewired"].get<std::string>() : "(no error)";
  EXPECT_NE(rewired.find("superpose_blendShape.A__B (A+B) is 1.0 with A at 1"), std::string::npos) << rewired;
  EXPECT_TRUE(s["rewired_kept"].get<bool>());
  EXPECT_FALSE(s["rewired_created"].get<bool>());
  const std::string driven = s["driven_muscle"].is_string() ? s["driven_muscle"].get<std::string>() : "(no error)";
  EXPECT_NE(driven.find("superpose_blendShape.C (C) is driven by user_mult"), std::string::npos) << driven;
}

// ---------------------------------------------------------------------------------- Blender
TEST(ExportBlender, DemoRigInBlenderMatchesEvaluateAndTheGlbImports) {
  if (!io::blender_available()) GTEST_SKIP() << "blender is not installed (apt-get install blender)";
  const ScratchDir scratch("blender");
  const std::string& d = scratch.path;
  const Rig r = with_rule(test::demo_gt_rig(), Rule::hierarchical);
  const auto cases = test::demo_cases(r, 4);
  io::write_blender_script(d + "/rig.py", r);
  io::write_gltf(d + "/rig.glb", r);
  test::write_cases(d + "/cases.json", cases);
  std::string out;
  const auto t0 = std::chrono::steady_clock::now();
  const int st = test::run_command("blender -b --factory-startup --python-exit-code 1 --python " + kTests +
                                       "/io/blender_check.py -- " + d + "/rig.py " + d + "/cases.json " + d + "/rig.bin " + d +
                                       "/rig.glb " + d + "/glb.bin " + d + "/summary.json",
                                   &out);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(st, 0) << out;
  const json s = io::read_json(d + "/summary.json");
  std::printf("blender: build %.2f s, %zu cases evaluated in %.2f s, whole run %.1f s\n", s["build_seconds"].get<double>(),
              cases.size(), s["evaluate_seconds"].get<double>(), secs);
  // Shape keys: Basis + every target, FACS names; a driver on every corrective.
  std::vector<std::string> keys = all_names(r);
  keys.insert(keys.begin(), "Basis");
  EXPECT_EQ(s["rig_keys"].get<std::vector<std::string>>(), keys);
  EXPECT_EQ(s["rig_drivers"].get<int>(), 16);
  EXPECT_EQ(s["key_info"]["shapes"]["AU12_L"]["label"], r.shapes[static_cast<size_t>(r.shape_index("AU12_L"))].label);
  EXPECT_EQ(s["rig_vertices"].get<int>(), r.neutral.num_vertices());
  EXPECT_NEAR(s["unit_scale"].get<double>(), 0.001, 1e-9);  // Blender stores it as float32
  const auto pos = test::read_f64_cases(d + "/rig.bin", cases.size(), r.neutral.V.rows());
  const double e = max_error(r, cases, [&](size_t i) { return pos[i]; });
  std::printf("blender rig (drivers firing): max error %.3g mm over %zu cases\n", e, cases.size());
  EXPECT_LT(e, 1e-3);
  // The correctives moved: without them the error would be large.
  EXPECT_GT(max_error(r, cases, [&](size_t i) { return pos[i]; }, false), 0.1);
  // The glTF import: names from extras.targetNames, same count, and the pure sum.
  EXPECT_EQ(s["glb_keys"].get<std::vector<std::string>>(), keys);
  EXPECT_EQ(s["glb_drivers"].get<int>(), 0);
  const io::GltfMesh g = io::read_glb(d + "/rig.glb");
  ASSERT_EQ(s["glb_vertices"].get<Eigen::Index>(), g.V.rows());
  const auto gp = test::read_f64_cases(d + "/glb.bin", cases.size(), g.V.rows());
  const double scale = g.extras["superpose"]["metres_per_unit"].get<double>();
  const double eg = max_error(
      r, cases, [&](size_t i) { return RowMatrix3d(gp[i] / scale); }, false);
  std::printf("blender glTF import (pure sum): max error %.3g mm\n", eg);
  EXPECT_LT(eg, 1e-3);
}

// The way back from a sculpt: the .blend carries the text block superpose_shapes_out.py, which
// writes the Basis and every muscle's shape key, as they stand, into a rig folder in the rig's
// frame and units (what `superpose fit --shapes-from` reads). In real Blender: AU01_L is
// sculpted to four fifths of its motion by a script, then the text block writes the folder; read
// back by read_rig, the neutral and the untouched shapes are the rig's and AU01_L is the sculpt,
// within float32 of the centred coordinates. Without a folder argument or a saved file it refuses.
TEST(ExportBlender, ASculptedShapeKeyGoesBackAsARigFolderForShapesFrom) {
  if (!io::blender_available()) GTEST_SKIP() << "blender is not installed (apt-get install blender)";
  const ScratchDir scratch("blender-sculpt");
  const std::string& d = scratch.path;
  const Rig r = test::demo_gt_rig();
  io::write_blender_script(d + "/rig.py", r);
  std::string out;
  ASSERT_EQ(test::run_command("blender -b --factory-startup --python-exit-code 1 --python " + d + "/rig.py -- --save " + d + "/rig.blend", &out), 0)
      << out;
  const std::string sculpt =
      "import bpy\n"
      "o = [o for o in bpy.data.objects if 'superpose_rule' in o.keys()][0]\n"
      "k = o.data.shape_keys\n"
      "b, s = k.reference_key.data, k.key_blocks['AU01_L'].data\n"
      "for i in range(len(b)): s[i].co = b[i].co + 0.8 * (s[i].co - b[i].co)\n";
  io::write_text_atomic(d + "/sculpt.py", sculpt);
  ASSERT_EQ(test::run_command("blender -b " + d + "/rig.blend --python-exit-code 1 --python " + d +
                                  "/sculpt.py --python-text superpose_shapes_out.py -- " + d + "/sculpted",
                              &out),
            0)
      << out;
  EXPECT_NE(out.find("superpose: wrote the neutral and " + std::to_string(r.shapes.size()) + " muscle shapes"), std::string::npos) << out;
  const Rig back = io::read_rig(d + "/sculpted");
  ASSERT_EQ(back.neutral.V.rows(), r.neutral.V.rows());
  EXPECT_EQ(back.neutral.F, r.neutral.F);
  EXPECT_TRUE(back.correctives.empty());
  ASSERT_EQ(back.shapes.size(), r.shapes.size());
  const double neutral_err = (back.neutral.V - r.neutral.V).cwiseAbs().maxCoeff();
  double sculpt_err = 0, other_err = 0;
  for (const auto& s : r.shapes) {
    const int k = back.shape_index(s.name);
    ASSERT_GE(k, 0) << s.name;
    const RowMatrix3d& got = back.shapes[static_cast<size_t>(k)].delta;
    if (s.name == "AU01_L") sculpt_err = (got - 0.8 * s.delta).cwiseAbs().maxCoeff();
    else other_err = std::max(other_err, (got - s.delta).cwiseAbs().maxCoeff());
  }
  std::printf("shapes back from Blender: neutral within %.2g mm, the sculpt %.2g, the others %.2g\n", neutral_err, sculpt_err, other_err);
  EXPECT_LT(neutral_err, 1e-4);
  EXPECT_LT(sculpt_err, 1e-4);
  EXPECT_LT(other_err, 1e-4);
  EXPECT_GT(r.shapes[static_cast<size_t>(r.shape_index("AU01_L"))].delta.cwiseAbs().maxCoeff(), 1.0);  // the sculpt is visible
  // An unsaved file and no folder: nothing to write next to, so it says how to run it.
  EXPECT_NE(test::run_command("blender -b --factory-startup --python-exit-code 1 --python " + d +
                                  "/rig.py --python-text superpose_shapes_out.py",
                              &out),
            0);
  EXPECT_NE(out.find("save the .blend first"), std::string::npos) << out;
}

TEST(ExportBlender, SyntheticRigsWithUvsMinRuleAndNoCorrectives) {
  if (!io::blender_available()) GTEST_SKIP() << "blender is not installed (apt-get install blender)";
  const ScratchDir scratch("blender2");
  const std::string& d = scratch.path;
  const Rig a = test::synthetic_rig({"AU01_L", "AU01_R", "AU02_L"}, {{"AU01_L", "AU01_R"}, {"AU01_L", "AU01_R", "AU02_L"}}, true,
                                    Rule::min);
  const Rig b = test::synthetic_rig({"AU01_L", "AU02_L"}, {}, true);
  int idx = 0;
  for (const Rig* r : {&a, &b}) {
    std::vector<Activations> cases{{{"AU01_L", 0.3}, {"AU02_L", 0.6}}, {{"AU01_L", 1.0}}};
    if (r == &a) cases[0]["AU01_R"] = 0.8;
    const std::string p = d + "/" + std::to_string(idx++);
    io::write_blender_script(p + ".py", *r);
    io::write_gltf(p + ".glb", *r);
    test::write_cases(p + ".json", cases);
    std::string out;
    ASSERT_EQ(test::run_command("blender -b --factory-startup --python-exit-code 1 --python " + kTests + "/io/blender_check.py -- " +
                                    p + ".py " + p + ".json " + p + ".bin " + p + ".glb " + p + ".glb.bin " + p + ".summary.json",
                                &out),
              0)
        << out;
    const auto pos = test::read_f64_cases(p + ".bin", cases.size(), r->neutral.V.rows());
    EXPECT_LT(max_error(*r, cases, [&](size_t i) { return pos[i]; }), 1e-3);
    const json s = io::read_json(p + ".summary.json");
    EXPECT_EQ(s["uv_layers"].get<int>(), 1);
    EXPECT_EQ(s["rig_drivers"].get<size_t>(), r->correctives.size());
    // The .glb with vertices split at the UV seam imports with the split kept; back through vertex_map.
    const io::GltfMesh g = io::read_glb(p + ".glb");
    ASSERT_EQ(s["glb_vertices"].get<Eigen::Index>(), g.V.rows());
    const auto map = g.extras["superpose"]["vertex_map"].get<std::vector<int>>();
    ASSERT_EQ(static_cast<Eigen::Index>(map.size()), g.V.rows());
    const auto gp = test::read_f64_cases(p + ".glb.bin", cases.size(), g.V.rows());
    double e = 0;
    for (size_t i = 0; i < cases.size(); ++i) {
      const RowMatrix3d X = evaluate(*r, cases[i], {false});
      for (size_t o = 0; o < map.size(); ++o)
        e = std::max(e, (gp[i].row(static_cast<Eigen::Index>(o)) / 0.001 - X.row(map[o])).norm());
    }
    EXPECT_LT(e, 1e-3);
  }
}

TEST(ExportBlender, BlendFileNeedsBlenderAndSaysSo) {
  const Rig r = test::synthetic_rig({"AU01_L"}, {}, false);
  const ScratchDir scratch("blend");
  const std::string& d = scratch.path;
  io::BlendFileOptions o;
  o.blender = "superpose-no-such-blender";
  try {
    io::write_blend_file(d + "/rig.blend", r, {}, o);
    ADD_FAILURE();
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("not found on PATH"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(d + "/rig.blend"));
  if (!io::blender_available()) return;
  io::write_blend_file(d + "/rig.blend", r);
  ASSERT_TRUE(fs::exists(d + "/rig.blend"));
  EXPECT_EQ(io::read_file(d + "/rig.blend").substr(0, 7), "BLENDER");
  for (const auto& e : fs::directory_iterator(d)) EXPECT_EQ(e.path().filename(), "rig.blend");  // no temporaries left
}

// ----------------------------------------------------------------------------------- the CLI
TEST(ExportCli, DemoRigAsGlbWithTheSessionAnimated) {
  const ScratchDir scratch("clidemo");
  const std::string& d = scratch.path;
  fs::create_directories(d + "/rig");
  io::write_rig_files(d + "/rig", test::demo_gt_rig());
  std::string out;
  const std::string session = std::string(SUPERPOSE_DATASETS) + "/ict-demo/session.json";
  ASSERT_EQ(test::run_command(std::string(SUPERPOSE_BINARY) + " export " + d + "/rig --format glb --animate " + session + " -o " + d +
                                  "/demo.glb",
                              &out),
            0)
      << out;
  validate(d + "/demo.glb");
  const io::GltfMesh g = io::read_glb(d + "/demo.glb");
  EXPECT_EQ(g.document["animations"][0]["extras"]["keyframes"].size(), 36u);
  EXPECT_EQ(g.target_names.size(), 36u);
}

TEST(ExportCli, EveryFormatFromARigFolder) {
  const ScratchDir scratch("cli");
  const std::string& d = scratch.path;
  const Rig r = test::synthetic_rig({"AU01_L", "AU01_R"}, {{"AU01_L", "AU01_R"}}, false, Rule::hierarchical);
  io::write_rig_files(d, r, {{"provenance", {{"session", "synthetic"}}}});
  const std::string bin = SUPERPOSE_BINARY;
  std::string out;
  for (const std::string f : {"glb", "maya", "blender", "json"}) {
    ASSERT_EQ(test::run_command(bin + " export " + d + " --format " + f + " -o " + d + "/out." + f, &out), 0) << out;
    EXPECT_TRUE(fs::exists(d + "/out." + f));
  }
  const json j = io::read_json(d + "/out.json");
  EXPECT_EQ(j["schema"], io::kRigSchema);
  EXPECT_EQ(j["rule"], "hierarchical");
  EXPECT_EQ(j["provenance"]["session"], "synthetic");
  EXPECT_EQ(io::read_glb(d + "/out.glb").target_names, all_names(r));
  ASSERT_EQ(test::run_command(bin + " export " + d + " --format obj -o " + d + "/objs", &out), 0) << out;
  const Rig q = io::read_rig(d + "/objs");
  const Activations a{{"AU01_L", 0.3}, {"AU01_R", 0.7}};
  EXPECT_LT((evaluate(q, a) - evaluate(r, a)).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_EQ(test::run_command(bin + " export " + d + " --format fbx -o " + d + "/x", &out), 2) << out;
  EXPECT_EQ(test::run_command(bin + " export " + d + " --format maya --animate x.json -o " + d + "/x", &out), 2) << out;
  EXPECT_EQ(test::run_command(bin + " export " + d + " --format blend --blender no-such-blender -o " + d + "/x.blend", &out), 4);
  EXPECT_NE(out.find("not found on PATH"), std::string::npos) << out;
  // A target of another topology is refused with the file named.
  io::write_text_atomic(d + "/shapes/AU01_R.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  EXPECT_EQ(test::run_command(bin + " export " + d + " --format glb -o " + d + "/bad.glb", &out), 3) << out;
  EXPECT_NE(out.find("AU01_R.obj"), std::string::npos) << out;
  EXPECT_NE(out.find("topology"), std::string::npos) << out;
}
