#include "superpose/io/json_util.hpp"
#include "superpose/io/markers_io.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <map>

using namespace superpose;
using nlohmann::json;

namespace {

// A small valid manifest (files are not checked unless a test asks).
json base_session() {
  return json::parse(R"({
    "name": "unit",
    "units": "mm",
    "rule": "product",
    "template": {"mesh": "template.obj", "markers": "template.markers.json"},
    "neutral": {"mesh": "scans/neutral.ply", "markers": "scans/neutral.markers.json"},
    "shapes": [{"name": "AU01_L", "label": "Inner Brow Raiser Left"}, "AU01_R", {"name": "AU12_L"}],
    "correctives": [["AU01_L", "AU01_R"]],
    "scans": [
      {"name": "AU01_L", "mesh": "scans/a.ply", "markers": "scans/a.markers.json", "activations": {"AU01_L": 1.0}},
      {"name": "AU01_L+AU01_R", "mesh": "scans/b.ply", "markers": "scans/b.markers.json",
       "activations": {"AU01_L": 0.5, "AU01_R": 1, "AU12_L": 0}}
    ]
  })");
}

Session parse(const std::string& text, std::vector<std::string>* warnings = nullptr) {
  return io::parse_session(text, "session.json", "/nowhere", warnings, false);
}

// parse_session must throw E whose message contains "session.json" and every part.
template <typename E = InvalidInputError>
void expect_rejected(const std::string& text, std::initializer_list<const char*> parts, const char* file = "session.json") {
  try {
    parse(text);
    ADD_FAILURE() << "accepted: " << text.substr(0, 200);
  } catch (const E& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find(file), std::string::npos) << m;
    for (const char* p : parts) EXPECT_NE(m.find(p), std::string::npos) << "'" << p << "' not in: " << m;
  }
}
void expect_rejected(const json& j, std::initializer_list<const char*> parts) { expect_rejected(j.dump(), parts); }

template <typename E, typename F>
void expect_error(F&& f, std::initializer_list<std::string> parts) {
  try {
    f();
    ADD_FAILURE() << "no error";
  } catch (const E& e) {
    const std::string m = e.what();
    for (const auto& p : parts) EXPECT_NE(m.find(p), std::string::npos) << "'" << p << "' not in: " << m;
  }
}

void write(const std::string& path, const std::string& text) {
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  std::ofstream(path) << text;
}

}  // namespace

TEST(SessionIo, BundledDemoSessionReads) {
  std::vector<std::string> warnings;
  const Session s = io::read_session(std::string(SUPERPOSE_DATASETS) + "/ict-demo/session.json", &warnings);
  EXPECT_EQ(s.shapes.size(), 20u);
  EXPECT_EQ(s.scans.size(), 36u);
  EXPECT_EQ(s.correctives.size(), 16u);
  EXPECT_EQ(s.rule, Rule::product);
  // The folder stands for its session.json: the same session, the same resolved paths.
  const Session f = io::read_session(std::string(SUPERPOSE_DATASETS) + "/ict-demo");
  EXPECT_EQ(f.scans.size(), 36u);
  EXPECT_EQ(f.template_mesh_path, s.template_mesh_path);
  EXPECT_EQ(f.scans[3].mesh_path, s.scans[3].mesh_path);
  // A folder without one is refused, saying what was expected.
  const std::string empty = test::temp_dir("no-session");
  try {
    io::read_session(empty);
    ADD_FAILURE() << "a folder without session.json read";
  } catch (const InvalidInputError& e) {
    EXPECT_NE(std::string(e.what()).find("a folder without a session.json"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(empty);
}

TEST(SessionIo, ValidManifestFieldsAndDefaults) {
  std::vector<std::string> w;
  const Session s = parse(base_session().dump(), &w);
  EXPECT_EQ(s.name, "unit");
  ASSERT_EQ(s.shapes.size(), 3u);
  EXPECT_EQ(s.shapes[0].label, "Inner Brow Raiser Left");
  EXPECT_EQ(s.shapes[1].label, "Inner Brow Raiser Right");  // from the FACS table when not given
  EXPECT_EQ(s.template_mesh_path, "/nowhere/template.obj");
  EXPECT_EQ(s.scans[1].mesh_path, "/nowhere/scans/b.ply");
  EXPECT_EQ(s.scans[1].activations.size(), 2u);  // a zero weight is not an activation
  EXPECT_EQ(s.scans[1].activations.at("AU01_L"), 0.5);
  EXPECT_TRUE(w.empty());
  // Defaults: units mm, rule product, name from the folder; an unknown field and a non-FACS name are warnings only.
  json j = base_session();
  j.erase("units");
  j.erase("rule");
  j.erase("name");
  j["colour"] = "blue";
  j["shapes"].push_back("Squint");
  const Session d = parse(j.dump(), &w);
  EXPECT_EQ(d.units, Units::mm);
  EXPECT_EQ(d.rule, Rule::product);
  EXPECT_EQ(d.name, "nowhere");
  ASSERT_EQ(w.size(), 2u);
  EXPECT_NE(w[0].find("unknown field 'colour'"), std::string::npos) << w[0];
  EXPECT_NE(w[1].find("'Squint' is not a FACS action unit"), std::string::npos) << w[1];
  j["units"] = "cm";
  j["rule"] = "hierarchical";
  EXPECT_EQ(parse(j.dump()).units, Units::cm);
  EXPECT_EQ(parse(j.dump()).rule, Rule::hierarchical);
}

TEST(SessionIo, WarningsForReusedMeshesAndUnknownScanFields) {
  json j = base_session();
  j["scans"][1]["mesh"] = "scans/a.ply";
  j["scans"][0]["activation"] = {{"AU01_L", 1}};  // a typo next to the real field
  std::vector<std::string> w;
  const Session s = parse(j.dump(), &w);
  EXPECT_EQ(s.scans.size(), 2u);
  ASSERT_EQ(w.size(), 2u);
  EXPECT_NE(w[0].find("scans[0] (AU01_L): unknown field 'activation' ignored"), std::string::npos) << w[0];
  EXPECT_NE(w[1].find("scans (AU01_L+AU01_R).mesh: the same file as AU01_L's (/nowhere/scans/a.ply)"), std::string::npos) << w[1];
  j = base_session();
  j["scans"][0]["mesh"] = "scans/neutral.ply";
  w.clear();
  parse(j.dump(), &w);
  ASSERT_EQ(w.size(), 1u);
  EXPECT_NE(w[0].find("the same file as neutral's"), std::string::npos) << w[0];
}

TEST(SessionIo, UnknownShapeNames) {
  json j = base_session();
  j["scans"][0]["activations"]["AU99"] = 1.0;
  expect_rejected(j, {"scans[0] (AU01_L).activations.AU99", "unknown shape"});
  j = base_session();
  j["correctives"].push_back({"AU01_L", "AU77"});
  expect_rejected(j, {"correctives[1]", "unknown shape 'AU77'"});
  j = base_session();
  j["correctives"].push_back("AU01_R+AU55");
  expect_rejected(j, {"correctives[1]", "unknown shape 'AU55'"});
}

TEST(SessionIo, DuplicateShapeAndScanNames) {
  json j = base_session();
  j["shapes"].push_back({{"name", "AU01_R"}});
  expect_rejected(j, {"shapes[3].name", "duplicate shape name 'AU01_R'"});
  j = base_session();
  j["scans"].push_back(j["scans"][0]);
  expect_rejected(j, {"scans[2] (AU01_L).name", "duplicate scan name 'AU01_L'"});
}

TEST(SessionIo, ActivationsOutsideTheUnitIntervalOrNotNumbers) {
  for (const char* bad : {"1.5", "-0.25", "1e9"}) {
    json j = base_session();
    j["scans"][1]["activations"]["AU01_R"] = json::parse(bad);
    expect_rejected(j, {"scans[1] (AU01_L+AU01_R).activations.AU01_R", "outside [0, 1]"});
  }
  for (const char* bad : {"\"1\"", "true", "null", "[1]"}) {
    json j = base_session();
    j["scans"][0]["activations"]["AU01_L"] = json::parse(bad);
    expect_rejected(j, {"scans[0] (AU01_L).activations.AU01_L", "expected a number in [0, 1]"});
  }
  json j = base_session();
  j["scans"][0]["activations"] = json::object({{"AU01_L", 0}});
  expect_rejected(j, {"scans[0] (AU01_L).activations", "no muscle action is active"});
  j["scans"][0]["activations"] = json::array();
  expect_rejected(j, {"scans[0] (AU01_L).activations", "missing or not an object"});
}

TEST(SessionIo, CorrectiveMembers) {
  json j = base_session();
  j["correctives"] = json::parse(R"([["AU01_L"]])");
  expect_rejected(j, {"correctives[0]", "at least two members, got 1"});
  j["correctives"] = json::parse(R"(["AU01_L"])");
  expect_rejected(j, {"correctives[0]", "at least two members, got 1"});
  j["correctives"] = json::parse(R"([["AU01_L", "AU01_L"]])");
  expect_rejected(j, {"correctives[0]", "repeated member"});
  j["correctives"] = json::parse(R"([["AU01_L", "AU01_R"], "AU01_R+AU01_L"])");
  expect_rejected(j, {"correctives[1]", "AU01_R+AU01_L is declared twice"});
  j["correctives"] = json::parse(R"([["AU01_L", 3]])");
  expect_rejected(j, {"correctives[0]", "expected an array of shape names"});
  j["correctives"] = json::parse("[7]");
  expect_rejected(j, {"correctives[0]", "expected an array of shape names or an \"A+B\" string"});
  j["correctives"] = "AU01_L+AU01_R";
  expect_rejected(j, {"correctives", "expected an array of member lists"});
}

TEST(SessionIo, UnitsRuleAndNames) {
  json j = base_session();
  j["units"] = "inch";
  expect_rejected(j, {"units", "unknown units 'inch' (expected mm, cm or m)"});
  j = base_session();
  j["rule"] = "max";
  expect_rejected(j, {"rule", "unknown activation rule 'max'"});
  j = base_session();
  j["shapes"][1] = "AU01/R";
  expect_rejected(j, {"shapes[1].name", "cannot appear in a file name"});
  j = base_session();
  j["shapes"][1] = "AU01_L+AU01_R";
  expect_rejected(j, {"shapes[1].name", "reserved for combinations"});
  j = base_session();
  j["scans"][0]["name"] = "../escape";
  expect_rejected(j, {"scans[0].name", "cannot appear in a file name"});
  j["scans"][0]["name"] = " AU01_L";
  expect_rejected(j, {"scans[0].name", "leading or trailing spaces"});
  j = base_session();
  j["neutral"]["mesh"] = "template.obj";
  expect_rejected(j, {"neutral.mesh", "is the template mesh itself"});
}

TEST(SessionIo, WrongJsonTypes) {
  struct Case {
    const char* pointer;
    const char* value;
    std::vector<const char*> parts;
  };
  const std::vector<Case> all = {
      {"/units", "10", {"units: expected a string, got number"}},
      {"/rule", "[]", {"rule: expected a string, got array"}},
      {"/name", "false", {"name: expected a string, got boolean"}},
      {"/template", "\"template.obj\"", {"template: expected an object with \"mesh\" and \"markers\""}},
      {"/neutral/mesh", "1", {"neutral.mesh: expected a string, got number"}},
      {"/neutral/markers", "\"\"", {"neutral.markers: empty"}},
      {"/shapes", "{}", {"shapes: missing or not an array"}},
      {"/shapes/0", "5", {"shapes[0]: expected a shape name or"}},
      {"/shapes/0/label", "5", {"shapes[0].label: expected a string, got number"}},
      {"/scans", "3", {"scans: missing or not an array"}},
      {"/scans/0", "\"AU01_L\"", {"scans[0]: expected an object"}},
      {"/scans/1/mesh", "null", {"scans[1] (AU01_L+AU01_R).mesh: expected a string, got null"}},
      {"/scans/0/name", "{}", {"scans[0].name: expected a string, got object"}},
  };
  for (const auto& c : all) {
    json j = base_session();
    j[json::json_pointer(c.pointer)] = json::parse(c.value);
    SCOPED_TRACE(c.pointer);
    try {
      parse(j.dump());
      ADD_FAILURE() << "accepted";
    } catch (const InvalidInputError& e) {
      for (const char* p : c.parts) EXPECT_NE(std::string(e.what()).find(p), std::string::npos) << e.what();
    }
  }
  for (const char* field : {"template", "neutral", "shapes", "scans"}) {
    json j = base_session();
    j.erase(field);
    expect_rejected(j, {field, "missing"});
  }
  expect_rejected(std::string("[1, 2]"), {"(top level): expected an object"});
  // Every problem at once, one line each.
  json j = base_session();
  j["units"] = "inch";
  j["rule"] = "max";
  j["scans"][0]["activations"]["AU01_L"] = 2;
  expect_rejected(j, {"3 problems in the session", "\n  session.json: units", "\n  session.json: rule",
                      "\n  session.json: scans[0] (AU01_L).activations.AU01_L"});
}

TEST(SessionIo, InvalidJsonAndDuplicateKeys) {
  expect_rejected<IoError>("{\"name\": \"x\",, }", {"invalid JSON at byte 14"});
  expect_rejected<IoError>("{\"name\": \"x\"", {"invalid JSON"});
  expect_rejected<IoError>("", {"invalid JSON: the file is empty"});
  expect_rejected<IoError>("  \n", {"the file is empty"});
  std::string dup = base_session().dump();
  dup.replace(dup.find("\"AU01_L\":1.0"), 12, "\"AU01_L\":1.0,\"AU01_L\":0.5");
  expect_rejected<IoError>(dup, {"duplicate key 'AU01_L' in scans[0].activations"});
  expect_rejected<IoError>("{\"units\": \"mm\", \"units\": \"cm\"}", {"duplicate key 'units' in the top-level object"});
  expect_rejected<IoError>(std::string(600, '[') + std::string(600, ']'), {"JSON nested deeper than 512 levels"});
  EXPECT_NO_THROW(io::parse_json(std::string(100, '[') + std::string(100, ']'), "x.json"));
  // Keys may repeat in different objects.
  EXPECT_NO_THROW(io::parse_json("{\"a\": {\"k\": 1}, \"b\": {\"k\": 2}, \"c\": [{\"k\": 1}, {\"k\": 2}]}", "x.json"));
  expect_error<IoError>([] { io::parse_json("{\"c\": [{\"k\": 1}, [0, {\"k\": 2, \"k\": 3}]]}", "x.json"); },
                        {"x.json: duplicate key 'k' in c[1][1]"});
}

TEST(SessionIo, MissingFilesAreListed) {
  const std::string d = test::temp_dir("missing");
  write(d + "/session.json", base_session().dump());
  std::filesystem::create_directories(d + "/scans/a.ply");  // a folder where a file is expected
  try {
    io::read_session(d + "/session.json");
    FAIL() << "accepted";
  } catch (const InvalidInputError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("8 problems"), std::string::npos) << m;
    EXPECT_NE(m.find("session.json: template.mesh: file not found: " + d + "/template.obj"), std::string::npos) << m;
    EXPECT_NE(m.find("neutral.markers: file not found: " + d + "/scans/neutral.markers.json"), std::string::npos) << m;
    EXPECT_NE(m.find("scans[0] (AU01_L).mesh: is a folder, expected a file: " + d + "/scans/a.ply"), std::string::npos) << m;
    EXPECT_NE(m.find("scans[1] (AU01_L+AU01_R).markers: file not found"), std::string::npos) << m;
  }
  expect_error<IoError>([&] { io::read_session(d + "/nope.json"); }, {d + "/nope.json", "cannot open"});
}

// ------------------------------------------------------------------------------------------ markers
TEST(MarkersIo, MalformedMarkerFiles) {
  EXPECT_EQ(io::parse_markers("{\"markers\": {\"a\": [1, 2, 3.5]}}", "m.json").at("a").z(), 3.5);
  const std::pair<const char*, const char*> cases[] = {
      {"[1, 2, 3]", "m.json: expected {\"markers\": {name: [x, y, z], ...}}, got a JSON array"},
      {"{\"a\": [1, 2, 3]}", "an object without \"markers\""},
      {"{\"markers\": [1, 2, 3]}", "m.json: markers: expected an object of name: [x, y, z], got a JSON array"},
      {"{\"markers\": {\"a\": [1, 2]}}", "m.json: markers.a: expected [x, y, z], got [1,2]"},
      {"{\"markers\": {\"a\": [1, 2, \"3\"]}}", "m.json: markers.a: expected three numbers"},
      {"{\"markers\": {\"a\": {\"x\": 1}}}", "m.json: markers.a: expected [x, y, z]"},
      {"{\"markers\": {\"a\": [1, 2, 1e999]}}", "m.json: invalid JSON ([json.exception.out_of_range.406] number overflow"},
      {"{\"markers\": {\"\": [1, 2, 3]}}", "m.json: markers: empty marker name"},
      {"{\"markers\": {\"a\": [1, 2, 3], \"a\": [1, 2, 3]}}", "m.json: duplicate key 'a' in markers"},
      {"{\"markers\": {\"a\": [1, 2, 3]}", "m.json: invalid JSON"},
  };
  for (const auto& [text, part] : cases) expect_error<IoError>([&] { io::parse_markers(text, "m.json"); }, {part});
}

TEST(MarkersIo, TemplateMarkerIndices) {
  const TemplateMarkers t = io::parse_template_markers("{\"nose_tip\": 4, \"chin\": 0}", "t.json", 5);
  EXPECT_EQ(t.at("nose_tip"), 4);
  const std::pair<const char*, const char*> cases[] = {
      {"{\"nose_tip\": 5}", "t.json: nose_tip: vertex index 5 out of range (the template has 5 vertices)"},
      {"{\"nose_tip\": 99999999999}", "t.json: nose_tip: vertex index 99999999999 out of range (the template has 5 vertices)"},
      {"{\"nose_tip\": -1}", "t.json: nose_tip: expected a non-negative vertex index, got -1"},
      {"{\"nose_tip\": 1.5}", "t.json: nose_tip: expected a non-negative vertex index, got 1.5"},
      {"{\"nose_tip\": \"4\"}", "t.json: nose_tip: expected a non-negative vertex index, got \"4\""},
      {"{\"markers\": {\"nose_tip\": 4}}", "t.json: markers: expected a non-negative vertex index"},
      {"[4]", "t.json: expected an object of name: vertex_index, got a JSON array"},
      {"{\"a\": 1, \"a\": 2}", "t.json: duplicate key 'a'"},
  };
  for (const auto& [text, part] : cases)
    expect_error<IoError>([&] { io::parse_template_markers(text, "t.json", 5); }, {part});
}

// ------------------------------------------------------------------------------------------ load_session
namespace {
// On disk: a 6 x 6 grid template with markers at four corners and the centre, the grid as the neutral scan with
// all of them, and one expression scan whose markers are the given names.
std::string session_on_disk(const std::vector<std::string>& scan_marker_names, const std::string& template_markers) {
  const std::string d = test::temp_dir("load");
  const Mesh grid = test::make_grid(6, 6, 10.0);
  std::filesystem::create_directories(d + "/scans");
  io::write_obj(d + "/template.obj", grid);
  io::write_ply(d + "/scans/neutral.ply", grid);
  io::write_ply(d + "/scans/a.ply", grid);
  write(d + "/template.markers.json", template_markers);
  const std::map<std::string, int> at = {{"p0", 0}, {"p1", 5}, {"p2", 30}, {"p3", 35}, {"p4", 14}};
  MarkerSet neutral, scan;
  for (const auto& [n, v] : at) neutral[n] = grid.vertex(v);
  for (const auto& n : scan_marker_names) scan[n] = grid.vertex(at.at(n));
  io::write_markers(d + "/scans/neutral.markers.json", neutral);
  io::write_markers(d + "/scans/a.markers.json", scan);
  json j = base_session();
  j["scans"].erase(1);
  write(d + "/session.json", j.dump());
  return d;
}
const char* kTemplateMarkers = R"({"p0": 0, "p1": 5, "p2": 30, "p3": 35, "p4": 14})";
}  // namespace

TEST(SessionIo, LoadSessionCrossChecks) {
  {
    const std::string d = session_on_disk({"p0", "p1", "p2"}, kTemplateMarkers);
    const io::SessionData data = io::load_session(io::read_session(d + "/session.json"));
    EXPECT_EQ(data.template_mesh.num_vertices(), 36);
    EXPECT_EQ(data.template_markers.at("p4"), 14);
    EXPECT_EQ(data.neutral.markers.size(), 5u);
    ASSERT_EQ(data.scans.size(), 1u);
    EXPECT_EQ(data.scans[0].markers.size(), 3u);
    EXPECT_EQ(data.scans[0].activations.at("AU01_L"), 1.0);
  }
  {
    const std::string d = session_on_disk({"p0", "p1"}, kTemplateMarkers);
    expect_error<InvalidInputError>([&] { io::load_session(io::read_session(d + "/session.json")); },
                                    {d + "/scans/a.markers.json", "scan 'AU01_L'", "matching 2 template markers",
                                     "at least three"});
  }
  {
    const std::string d = session_on_disk({"p0", "p1", "p2"}, R"({"p0": 0, "p1": 5, "p2": 36})");
    expect_error<IoError>([&] { io::load_session(io::read_session(d + "/session.json")); },
                          {d + "/template.markers.json", "p2: vertex index 36 out of range (the template has 36 vertices)"});
  }
  {
    const std::string d = session_on_disk({"p0", "p1", "p2"}, R"({"p0": 0, "p1": 5})");
    expect_error<InvalidInputError>([&] { io::load_session(io::read_session(d + "/session.json")); },
                                    {d + "/template.markers.json", "2 markers; at least three"});
  }
  {
    const std::string d = session_on_disk({"p0", "p1", "p2"}, kTemplateMarkers);
    write(d + "/scans/a.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                              "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n");
    expect_error<IoError>([&] { io::load_session(io::read_session(d + "/session.json")); },
                          {d + "/scans/a.ply", "3 vertices and 1 faces", "truncated file"});
    write(d + "/scans/a.markers.json", "{\"markers\": {\"p0\": [0, 0]}}");
    io::write_ply(d + "/scans/a.ply", test::make_grid(3, 3, 1.0));
    expect_error<IoError>([&] { io::load_session(io::read_session(d + "/session.json")); },
                          {d + "/scans/a.markers.json", "markers.p0: expected [x, y, z]"});
  }
}

// auto keeps every sample within the vertex budget; past it each scan is reduced to its share of it;
// --scan-spacing full and a given spacing are honoured whatever the budget.
TEST(SessionIo, DenseScansAreReadWithinTheVertexBudget) {
  const std::string d = session_on_disk({"p0", "p1", "p2"}, kTemplateMarkers);
  const int dense = 101 * 101;
  io::write_ply(d + "/scans/a.ply", test::make_grid(101, 101, 0.5));  // 50 x 50 mm at 0.5 mm
  const Session s = io::read_session(d + "/session.json");
  auto reduced_edge = [](const io::SessionData& data) { return median_edge_length(data.scans[0].mesh.V, data.scans[0].mesh.F); };
  {
    const io::SessionData data = io::load_session(s);  // 10237 vertices: far within the default budget
    EXPECT_EQ(data.scan_spacing, 0.0);
    EXPECT_EQ(data.num_scans_reduced(), 0);
    EXPECT_EQ(data.scans[0].mesh.num_vertices(), dense);
  }
  {
    io::LoadOptions lo;
    lo.scan_vertex_budget = 4000;  // 2000 a scan
    const io::SessionData data = io::load_session(s, lo);
    ASSERT_EQ(data.scan_reductions.size(), 2u);
    EXPECT_EQ(data.scan_reductions[0].vertices_after, 36);  // the neutral is within its share
    EXPECT_EQ(data.scan_reductions[0].spacing, 0.0);
    EXPECT_EQ(data.scan_reductions[1].vertices_before, dense);
    EXPECT_EQ(data.scan_reductions[1].vertices_after, data.scans[0].mesh.num_vertices());
    EXPECT_LE(data.scans[0].mesh.num_vertices(), 2000);
    EXPECT_GT(data.scans[0].mesh.num_vertices(), 1000);
    // The larger of an even mesh of 2000 vertices over 2500 mm^2 and the grid's own edges thinned
    // to 2000 vertices.
    const Mesh grid = test::make_grid(101, 101, 0.5);
    const double expected = std::max(std::sqrt(2.0 / std::sqrt(3.0) * 2500.0 / 2000.0),
                                     median_edge_length(grid.V, grid.F) * std::sqrt(dense / 2000.0));
    EXPECT_NEAR(data.scan_spacing, expected, 1e-9);
    EXPECT_EQ(data.scan_reductions[1].spacing, data.scan_spacing);
    lo.scan_vertex_budget = 2 * dense / kShareSlack * 1.01;  // the scan 1.19 times its share: within the slack
    EXPECT_EQ(io::load_session(s, lo).num_scans_reduced(), 0);
    lo.scan_vertex_budget = 4000;
    lo.scan_spacing = -1.0;  // full: the budget does not apply
    const io::SessionData full = io::load_session(s, lo);
    EXPECT_EQ(full.scan_spacing, 0.0);
    EXPECT_EQ(full.scans[0].mesh.num_vertices(), dense);
  }
  {
    io::LoadOptions lo;
    lo.scan_spacing = 2.0;  // a given spacing: every scan with shorter edges, whatever the budget
    const io::SessionData data = io::load_session(s, lo);
    EXPECT_EQ(data.scan_spacing, 2.0);
    EXPECT_EQ(data.neutral.mesh.num_vertices(), 36);  // 10 mm edges: left as it is
    EXPECT_EQ(data.num_scans_reduced(), 1);
    EXPECT_GE(reduced_edge(data), 0.8 * 2.0);
    EXPECT_LE(reduced_edge(data), 4.0 / 3.0 * 2.0);
  }
}

TEST(SessionIo, WriteSessionReadsBack) {
  const std::string d = session_on_disk({"p0", "p1", "p2"}, kTemplateMarkers);
  const Session s = io::read_session(d + "/session.json");
  io::write_session(d + "/copy.json", s);
  const Session r = io::read_session(d + "/copy.json");
  EXPECT_EQ(r.template_mesh_path, s.template_mesh_path);
  EXPECT_EQ(r.scans.size(), s.scans.size());
  EXPECT_EQ(r.scans[0].markers_path, s.scans[0].markers_path);
  EXPECT_EQ(r.correctives, s.correctives);
  ASSERT_EQ(r.shapes.size(), s.shapes.size());
  EXPECT_EQ(r.shapes[1].label, s.shapes[1].label);
}
