// `superpose validate` end to end on the bundled demo: the ground-truth rig passes the limits, a rig
// with a deliberately wrong shape exits 6 naming the captures it spoils, the report is written, and
// bad command lines and rigs get their exit codes.
#include "bench/gt_rig.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/markers_io.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/io/session_io.hpp"
#include "support/fixtures.hpp"

#include "support/run_cli.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <set>
#include <string>

using namespace superpose;

namespace {

using test::CmdResult;
CmdResult run(const std::string& args) { return test::run_superpose(args); }

const std::string kDemo = std::string(SUPERPOSE_DATASETS) + "/ict-demo";

}  // namespace

TEST(ValidateCli, GroundTruthPassesAndAWrongShapeExits6NamingItsCaptures) {
  const std::string dir = test::temp_dir("validate-cli");
  const Session s = io::read_session(kDemo + "/session.json");
  Rig gt = bench::read_gt_rig(kDemo, s);
  io::make_directories(dir + "/gt");
  io::write_rig_files(dir + "/gt", gt);
  Rig wrong = gt;
  wrong.shapes[static_cast<size_t>(wrong.shape_index("AU12_L"))].delta *= 2.0;
  {  // ... and a brow lowerer that also pulls 2 mm at the chin, as a stray pull of a fit would
    const TemplateMarkers markers = io::read_template_markers(kDemo + "/template.markers.json", gt.neutral.num_vertices());
    const Eigen::Vector3d chin = gt.neutral.vertex(markers.at("chin"));
    RowMatrix3d& d = wrong.shapes[static_cast<size_t>(wrong.shape_index("AU04_L"))].delta;
    for (int v = 0; v < gt.neutral.num_vertices(); ++v)
      d.row(v) += test::bump(gt.neutral.vertex(v), chin, 10.0, Eigen::Vector3d(0, 0, 2.0)).transpose();
  }
  io::make_directories(dir + "/wrong");
  io::write_rig_files(dir + "/wrong", wrong);
  const std::string session = kDemo + "/session.json";

  const CmdResult al = run("align " + session + " -o " + dir + "/align -q");
  ASSERT_EQ(al.code, 0) << al.out;
  const std::string reuse = " --alignment " + dir + "/align/alignment.json";

  const CmdResult ok = run("validate " + session + " " + dir + "/gt -q --max-rms 0.4" + reuse);
  ASSERT_EQ(ok.code, 0) << ok.out;
  EXPECT_EQ(ok.out.find("also moves skin by"), std::string::npos) << "the true shapes move skin only around their actions: " << ok.out;
  EXPECT_NE(ok.out.find("mean rig->scan RMS"), std::string::npos) << ok.out;
  const auto j = io::read_json(dir + "/gt/report/report.json");  // default REPORT_DIR: RIG_DIR/report
  EXPECT_EQ(j.at("schema"), "superpose.report/1");
  ASSERT_EQ(j.at("captures").size(), 36u);
  EXPECT_LT(j.at("summary").at("mean_rig_to_scan_rms_mm").get<double>(), 0.3);
  // The demo's scans miss some of the face in every capture (under the nose, the lids' folds):
  // the report and the console say how much.
  const double unseen = j.at("summary").at("unseen_share").get<double>();
  EXPECT_GT(unseen, 0.0);
  EXPECT_LT(unseen, 0.3);
  EXPECT_FALSE(j.at("summary").at("unseen_share_by_region").empty());
  EXPECT_NE(ok.out.find("no capture's scan covers"), std::string::npos) << ok.out;
  bool unseen_noted = false;
  for (const auto& note : j.at("notes")) unseen_noted = unseen_noted || note.get<std::string>().rfind("no capture's scan covers", 0) == 0;
  EXPECT_TRUE(unseen_noted) << j.at("notes").dump();
  EXPECT_EQ(j["captures"][0].at("images").size(), 2u);
  EXPECT_TRUE(std::filesystem::exists(dir + "/gt/report/report.csv"));
  const std::string html = io::read_file(dir + "/gt/report/report.html");
  EXPECT_GT(html.size(), 100000u);
  EXPECT_NE(html.find("data:image/png;base64,"), std::string::npos);
  EXPECT_NE(html.find("red: skin no capture covers"), std::string::npos) << "the unseen skin's render";

  const CmdResult bad = run("validate " + session + " " + dir + "/wrong -o " + dir + "/wrong-report --max-rms 0.4" + reuse);
  EXPECT_EQ(bad.code, 6) << bad.out;
  EXPECT_NE(bad.out.find("over the limits: AU12_L:"), std::string::npos) << bad.out;
  EXPECT_NE(bad.out.find("validation thresholds exceeded by"), std::string::npos) << bad.out;
  EXPECT_EQ(bad.out.find("over the limits: AU12_R:"), std::string::npos) << bad.out;
  EXPECT_EQ(bad.out.find("over the limits: AU01_L:"), std::string::npos) << bad.out;
  EXPECT_NE(bad.out.find("warning: shape AU04_L: AU04_L also moves skin by 2.0"), std::string::npos) << bad.out;
  EXPECT_NE(bad.out.find("in the chin"), std::string::npos) << bad.out;
  EXPECT_EQ(bad.out.find("shape AU12_L: "), std::string::npos) << "scaled, it still moves one patch: " << bad.out;
  // The report is written all the same, with the violations in it.
  const auto jb = io::read_json(dir + "/wrong-report/report.json");
  bool flagged = false;
  for (const auto& c : jb.at("captures"))
    if (c.at("name") == "AU12_L") flagged = !c.at("threshold_violations").empty();
  EXPECT_TRUE(flagged);
  // The true shapes reach every scan within a millimetre but for a few samples at the scans' rims;
  // AU12_L doubled misses the mouth corner's skin.
  double gt_missed = 0.0, wrong_missed = 0.0;
  for (const auto& c : j.at("captures")) {
    ASSERT_TRUE(c.at("scan_missed").is_number()) << c.at("name");
    gt_missed = std::max(gt_missed, c.at("scan_missed").get<double>());
  }
  for (const auto& c : jb.at("captures"))
    if (c.at("name") == "AU12_L") wrong_missed = c.at("scan_missed").get<double>();
  EXPECT_DOUBLE_EQ(j.at("miss_mm").get<double>(), 1.0);
  EXPECT_LT(gt_missed, 0.01);
  EXPECT_GT(wrong_missed, 0.05);
  std::printf("scan missed by 1 mm: true rig at most %.4f, AU12_L doubled %.4f\n", gt_missed, wrong_missed);
  // ... and --max-missed gates on it: the true rig passes 1 %, the wrong one is named at 5 %.
  EXPECT_EQ(run("validate " + session + " " + dir + "/gt -o " + dir + "/m1 -q --max-missed 1" + reuse).code, 0);
  const CmdResult missed = run("validate " + session + " " + dir + "/wrong -o " + dir + "/m2 -q --max-missed 5" + reuse);
  EXPECT_EQ(missed.code, 6) << missed.out;
  EXPECT_NE(missed.out.find("over the limits: AU12_L: scan missed by 1 mm"), std::string::npos) << missed.out;
  bool noted = false;
  for (const auto& n : jb.at("notes")) noted = noted || n.get<std::string>().find("shape AU04_L: AU04_L also moves skin") == 0;
  EXPECT_TRUE(noted) << jb.at("notes").dump();
  // p95 limit alone.
  EXPECT_EQ(run("validate " + session + " " + dir + "/wrong -o " + dir + "/r2 -q --max-p95 0.6" + reuse).code, 6);
}

TEST(ValidateCli, BadCommandLinesAndRigs) {
  const std::string session = kDemo + "/session.json";
  EXPECT_EQ(run("validate " + session).code, 2);                          // no RIG_DIR
  EXPECT_EQ(run("validate " + session + " x --max-rms abc").code, 2);      // not a number
  EXPECT_EQ(run("validate " + session + " x --miss-mm 0").code, 2);        // not > 0
  EXPECT_EQ(run("validate " + session + " x --max-missed 150").code, 2);   // a share above 100 %
  EXPECT_EQ(run("validate " + session + " x --max-missed -1").code, 2);    // negative
  EXPECT_EQ(run("validate " + session + " x --frobnicate").code, 2);       // unknown option
  EXPECT_EQ(run("validate " + session + " /nonexistent/rig").code, 4);     // no rig there
  // A rig of another topology than the session's template.
  const std::string dir = test::temp_dir("validate-cli-bad");
  Rig small;
  small.neutral = test::make_grid(4, 4, 1.0);
  small.shapes = {{"AU01_L", "Inner Brow Raiser Left", RowMatrix3d::Zero(16, 3)}};
  io::write_rig_files(dir, small);
  const CmdResult r = run("validate " + session + " " + dir + " -q");
  EXPECT_EQ(r.code, 3) << r.out;
  EXPECT_NE(r.out.find("vertices"), std::string::npos) << r.out;
  // A broken alignment file names itself.
  io::write_text_atomic(dir + "/alignment.json", "{\"scans\": {}}");
  Rig gt = bench::read_gt_rig(kDemo, io::read_session(session));
  io::make_directories(dir + "/gt");
  io::write_rig_files(dir + "/gt", gt);
  const CmdResult a = run("validate " + session + " " + dir + "/gt -q --alignment " + dir + "/alignment.json");
  EXPECT_EQ(a.code, 3) << a.out;
  EXPECT_NE(a.out.find("alignment.json"), std::string::npos) << a.out;
}

// Leave-one-out through the fitter, on a small session (the brows: four muscles, one combination).
TEST(ValidateCli, HoldoutRefitsWithoutEachCombinationCapture) {
  const std::string dir = test::temp_dir("validate-cli-holdout");
  nlohmann::json s = io::read_json(kDemo + "/session.json");
  auto abs = [](nlohmann::json& e) {
    e["mesh"] = kDemo + "/" + e["mesh"].get<std::string>();
    e["markers"] = kDemo + "/" + e["markers"].get<std::string>();
  };
  abs(s["template"]);
  abs(s["neutral"]);
  const std::set<std::string> keep = {"AU01_L", "AU01_R", "AU02_L", "AU02_R"};
  nlohmann::json scans = nlohmann::json::array(), shapes = nlohmann::json::array();
  for (auto e : s["scans"]) {
    bool all = true;
    for (const auto& [k, w] : e["activations"].items()) all = all && keep.count(k);
    if (!all || e["activations"].size() > 2) continue;
    abs(e);
    scans.push_back(e);
  }
  for (const auto& e : s["shapes"])
    if (keep.count(e["name"].get<std::string>())) shapes.push_back(e);
  s["scans"] = scans;
  s["shapes"] = shapes;
  s["correctives"] = nlohmann::json::array({nlohmann::json::array({"AU01_L", "AU01_R"}), nlohmann::json::array({"AU01_L", "AU02_L"})});
  io::write_json(dir + "/session.json", s);
  const Session mini = io::read_session(dir + "/session.json");
  ASSERT_EQ(mini.scans.size(), 6u);  // four single actions, two pairs
  io::make_directories(dir + "/rig");
  io::write_rig_files(dir + "/rig", bench::read_gt_rig(kDemo, mini));
  const CmdResult r = run("validate " + dir + "/session.json " + dir + "/rig -q --holdout");
  ASSERT_EQ(r.code, 0) << r.out;
  const auto j = io::read_json(dir + "/rig/report/report.json");
  int held = 0;
  for (const auto& c : j.at("captures")) {
    const bool combination = c.at("activations").size() > 1;
    EXPECT_EQ(!c.at("holdout").is_null(), combination) << c.at("name");
    if (!combination) continue;
    ++held;
    // The refit never saw this capture: it predicts it worse than the ground truth does, yet
    // within the reach of the fitted muscles.
    const double h = c.at("holdout").at("rms_mm").get<double>();
    EXPECT_GT(h, c.at("rig_to_scan").at("rms_mm").get<double>()) << c.at("name");
    EXPECT_LT(h, 3.0) << c.at("name");
    // Each pair's muscles have single-action captures of their own, so the refit keeps the rig's
    // muscles (here the truth's) and refits only the correctives; each pair's corrective is seen
    // in that pair's capture alone, so without it the corrective stays at zero and the refit
    // predicts the capture exactly as the rig's pure sum does.
    EXPECT_NEAR(h, c.at("rig_to_scan_pure").at("rms_mm").get<double>(), 1e-9) << c.at("name");
  }
  EXPECT_EQ(held, 2);
  EXPECT_TRUE(j.at("summary").at("mean_holdout_rms_mm").is_number());
  EXPECT_EQ(j.at("options").at("holdout"), true);
}
