// Broken sessions and meshes fed to `superpose info`: each must fail with its documented exit code (3 invalid input,
// 4 a file that cannot be read or parsed) and a message on stderr that names the file or field and the problem, and
// none may crash. Every case starts from a small valid copy of datasets/ict-demo (template, neutral, three captures).
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "support/fixtures.hpp"
#include "support/small_session.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <limits>
#include <map>
#include <sstream>
#include <string>
#include <sys/wait.h>
#include <vector>

namespace fs = std::filesystem;
using nlohmann::json;
using namespace superpose;
using test::make_small_session;
using test::slurp;
using test::spit;

namespace {

struct Result {
  int code = -1;      // exit code, or -1 when the process did not exit normally
  int signal = 0;     // the signal that ended it (a crash)
  std::string out, err;
};

// Runs `superpose ARGS` with stdout read through popen and stderr captured in a file.
Result run(const std::string& args, const std::string& err_file) {
  const std::string cmd = std::string(SUPERPOSE_BINARY) + " " + args + " 2>'" + err_file + "'";
  Result r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), p)) > 0) r.out.append(buf.data(), n);
  const int st = pclose(p);
  r.err = slurp(err_file);
  if (WIFSIGNALED(st)) {
    r.signal = WTERMSIG(st);
  } else if (WIFEXITED(st)) {
    r.code = WEXITSTATUS(st);
    // The shell reports a child killed by a signal as 128 + signal (130, SIGINT, is the documented interrupt).
    if (r.code > 128 && r.code != 130) r.signal = r.code - 128;
  }
  return r;
}

// Byte offset of the first vertex and of the first face in a binary PLY with float xyz and "uchar int" faces.
size_t ply_body(const std::string& bytes) { return bytes.find("end_header\n") + 11; }
int ply_count(const std::string& bytes, const std::string& element) {
  const size_t p = bytes.find("element " + element + " ");
  return std::stoi(bytes.substr(p + 9 + element.size()));
}

struct Case {
  const char* name;
  std::function<void(const std::string& dir, json& session)> breakit;  // session.json is rewritten afterwards unless
  bool keep_session_file;                                               // the case wrote it itself
  int code;
  std::vector<std::string> parts;  // all in stderr; "%D" is replaced by the session folder
};

std::string session_path(const std::string& d) { return d + "/session.json"; }

void check(const Case& c, const Result& r, const std::string& d) {
  EXPECT_EQ(r.signal, 0) << c.name << ": crashed with signal " << r.signal << "\n" << r.err;
  EXPECT_EQ(r.code, c.code) << c.name << ": stderr:\n" << r.err;
  for (std::string p : c.parts) {
    for (size_t at; (at = p.find("%D")) != std::string::npos;) p.replace(at, 2, d);
    EXPECT_NE(r.err.find(p), std::string::npos) << c.name << ": '" << p << "' not in stderr:\n" << r.err;
  }
  EXPECT_NE(r.err.find("superpose: error: "), std::string::npos) << c.name << ": " << r.err;
  EXPECT_TRUE(r.out.empty()) << c.name << ": a failed info printed a report:\n" << r.out.substr(0, 300);
}

}  // namespace

TEST(BrokenInputs, MissingSessionIsAnIoError) {
  const std::string d = test::temp_dir("nosession");
  const Result r = run("info " + d + "/session.json", d + "/err.txt");
  EXPECT_EQ(r.signal, 0);
  EXPECT_EQ(r.code, 4);
  EXPECT_NE(r.err.find(d + "/session.json: cannot open"), std::string::npos) << r.err;
}

TEST(BrokenInputs, TheSmallSessionIsValid) {
  const std::string d = make_small_session();
  const Result r = run("info " + session_path(d), d + "/err.txt");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("captures (3)"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("nothing looks wrong"), std::string::npos) << r.out;
  fs::remove_all(d);
}

TEST(BrokenInputs, EveryCaseFailsWithItsCodeAndMessage) {
  auto scan = [](const std::string& d, const std::string& n) { return d + "/scans/" + n + ".ply"; };
  const std::vector<Case> cases = {
      {"truncated PLY (half the file)",
       [&](const std::string& d, json&) {
         const std::string b = slurp(scan(d, "AU01_R"));
         spit(scan(d, "AU01_R"), b.substr(0, b.size() / 2));
       },
       false, 4, {"%D/scans/AU01_R.ply: binary PLY data ends inside face", "truncated file"}},
      {"PLY cut mid-face",
       [&](const std::string& d, json&) {
         const std::string b = slurp(scan(d, "AU01_R"));
         spit(scan(d, "AU01_R"), b.substr(0, b.size() - 5));
       },
       false, 4, {"%D/scans/AU01_R.ply: binary PLY data ends inside face", "truncated file"}},
      {"PLY header claims more faces than the data",
       [&](const std::string& d, json&) {
         std::string b = slurp(scan(d, "AU01_L"));
         const int nf = ply_count(b, "face");
         const std::string from = "element face " + std::to_string(nf) + "\n";
         b.replace(b.find(from), from.size(), "element face " + std::to_string(nf + 1000) + "\n");
         spit(scan(d, "AU01_L"), b);
       },
       false, 4, {"%D/scans/AU01_L.ply: binary PLY data ends inside face", "faces)"}},
      {"PLY header claims far more vertices than the data",
       [&](const std::string& d, json&) {
         std::string b = slurp(scan(d, "AU01_L"));
         const std::string from = "element vertex " + std::to_string(ply_count(b, "vertex")) + "\n";
         b.replace(b.find(from), from.size(), "element vertex 90000000\n");
         spit(scan(d, "AU01_L"), b);
       },
       false, 4, {"%D/scans/AU01_L.ply: the header declares 90000000 vertices", "bytes follow the header"}},
      {"NaN vertex",
       [&](const std::string& d, json&) {
         std::string b = slurp(scan(d, "AU01_L"));
         const float nan = std::numeric_limits<float>::quiet_NaN();
         std::memcpy(&b[ply_body(b) + 10 * 12 + 4], &nan, 4);
         spit(scan(d, "AU01_L"), b);
       },
       false, 4, {"%D/scans/AU01_L.ply: vertex 10 has a non-finite coordinate"}},
      {"Inf vertex in the neutral",
       [&](const std::string& d, json&) {
         std::string b = slurp(scan(d, "neutral"));
         const float inf = std::numeric_limits<float>::infinity();
         std::memcpy(&b[ply_body(b)], &inf, 4);
         spit(scan(d, "neutral"), b);
       },
       false, 4, {"%D/scans/neutral.ply: vertex 0 has a non-finite coordinate", "(inf, "}},
      {"face index out of range",
       [&](const std::string& d, json&) {
         std::string b = slurp(scan(d, "AU01_R"));
         const int32_t bad = 999999;
         std::memcpy(&b[ply_body(b) + static_cast<size_t>(ply_count(b, "vertex")) * 12 + 1], &bad, 4);
         spit(scan(d, "AU01_R"), b);
       },
       false, 4, {"%D/scans/AU01_R.ply: face 0 uses vertex index 999999, out of range"}},
      {"empty scan file", [&](const std::string& d, json&) { spit(scan(d, "AU01_R"), ""); }, false, 4,
       {"%D/scans/AU01_R.ply: empty file"}},
      {"garbage scan file",
       [&](const std::string& d, json&) {
         std::string junk(5000, '\0');
         for (size_t i = 0; i < junk.size(); ++i) junk[i] = static_cast<char>((i * 131) % 256);
         spit(scan(d, "AU01_L"), junk);
       },
       false, 4, {"%D/scans/AU01_L.ply: not a PLY file"}},
      {"missing scan file", [&](const std::string& d, json&) { fs::remove(scan(d, "AU01_L+AU01_R")); }, false, 3,
       {"%D/session.json: scans[2] (AU01_L+AU01_R).mesh: file not found: %D/scans/AU01_L+AU01_R.ply"}},
      {"a folder where the scan should be",
       [&](const std::string& d, json&) {
         fs::remove(scan(d, "AU01_R"));
         fs::create_directory(scan(d, "AU01_R"));
       },
       false, 3, {"scans[1] (AU01_R).mesh: is a folder, expected a file"}},
      {"missing template markers", [&](const std::string& d, json&) { fs::remove(d + "/template.markers.json"); }, false, 3,
       {"session.json: template.markers: file not found"}},
      {"unknown activation name", [](const std::string&, json& j) { j["scans"][0]["activations"]["AU99"] = 1.0; }, true, 3,
       {"session.json: scans[0] (AU01_L).activations.AU99: unknown shape"}},
      {"activation 1.5", [](const std::string&, json& j) { j["scans"][1]["activations"]["AU01_R"] = 1.5; }, true, 3,
       {"session.json: scans[1] (AU01_R).activations.AU01_R: weight 1.5 outside [0, 1]"}},
      {"activation as a string", [](const std::string&, json& j) { j["scans"][1]["activations"]["AU01_R"] = "full"; }, true, 3,
       {"scans[1] (AU01_R).activations.AU01_R: expected a number in [0, 1]"}},
      {"corrective with one member", [](const std::string&, json& j) { j["correctives"] = json::parse(R"([["AU01_L"]])"); },
       true, 3, {"session.json: correctives[0]: a corrective needs at least two members, got 1"}},
      {"corrective declared twice",
       [](const std::string&, json& j) { j["correctives"] = json::parse(R"([["AU01_L", "AU01_R"], "AU01_R+AU01_L"])"); }, true,
       3, {"session.json: correctives[1]: the corrective AU01_R+AU01_L is declared twice"}},
      {"duplicate scan name", [](const std::string&, json& j) { j["scans"][2]["name"] = "AU01_R"; }, true, 3,
       {"session.json: scans[2] (AU01_R).name: duplicate scan name 'AU01_R'"}},
      {"duplicate shape name", [](const std::string&, json& j) { j["shapes"].push_back(j["shapes"][0]); }, true, 3,
       {"session.json: shapes[2].name: duplicate shape name 'AU01_L'"}},
      {"bad units", [](const std::string&, json& j) { j["units"] = "furlongs"; }, true, 3,
       {"session.json: units: unknown units 'furlongs' (expected mm, cm or m)"}},
      {"unknown rule", [](const std::string&, json& j) { j["rule"] = "sum"; }, true, 3,
       {"session.json: rule: unknown activation rule 'sum'"}},
      {"scan name unusable as a file name", [](const std::string&, json& j) { j["scans"][0]["name"] = "../AU01_L"; }, true, 3,
       {"session.json: scans[0].name: '../AU01_L' contains '/'"}},
      {"shapes not an array", [](const std::string&, json& j) { j["shapes"] = "AU01_L AU01_R"; }, true, 3,
       {"session.json: shapes: missing or not an array"}},
      {"top level not an object",
       [](const std::string& d, json&) { spit(d + "/session.json", "[\"template.obj\"]"); }, false, 3,
       {"session.json: (top level): expected an object"}},
      {"invalid JSON",
       [](const std::string& d, json&) {
         const std::string s = slurp(d + "/session.json");
         spit(d + "/session.json", s.substr(0, s.size() / 2));
       },
       false, 4, {"%D/session.json: invalid JSON at byte"}},
      {"JSON nested 200000 deep",
       [](const std::string& d, json&) { spit(d + "/session.json", std::string(200000, '[') + std::string(200000, ']')); },
       false, 4, {"%D/session.json: JSON nested deeper than 512 levels"}},
      {"empty session.json", [](const std::string& d, json&) { spit(d + "/session.json", ""); }, false, 4,
       {"%D/session.json: invalid JSON: the file is empty"}},
      {"duplicate JSON key",
       [](const std::string& d, json& j) {
         std::string s = j.dump(1);
         s.replace(s.find("\"units\""), 7, "\"units\": \"cm\",\n \"units\"");
         spit(d + "/session.json", s);
       },
       false, 4, {"%D/session.json: duplicate key 'units' in the top-level object"}},
      {"template marker index out of range",
       [](const std::string& d, json&) {
         json t = io::read_json(d + "/template.markers.json");
         t["nose_tip"] = 8060;
         spit(d + "/template.markers.json", t.dump());
       },
       false, 4, {"%D/template.markers.json: nose_tip: vertex index 8060 out of range (the template has 8060 vertices)"}},
      {"scan with fewer than three shared markers",
       [](const std::string& d, json&) {
         json m = io::read_json(d + "/scans/AU01_L.markers.json");
         json keep = json::object();
         keep["mk_forehead_C"] = m["markers"]["mk_forehead_C"];
         keep["mk_temple_L"] = m["markers"]["mk_temple_L"];
         spit(d + "/scans/AU01_L.markers.json", json{{"markers", keep}}.dump());
       },
       false, 3, {"%D/scans/AU01_L.markers.json: scan 'AU01_L' has markers matching 2 template markers"}},
      {"neutral markers off the template",
       [](const std::string& d, json&) {
         json m = io::read_json(d + "/scans/neutral.markers.json");
         json renamed = json::object();
         for (const auto& [k, v] : m["markers"].items()) renamed["x_" + k] = v;
         spit(d + "/scans/neutral.markers.json", json{{"markers", renamed}}.dump());
       },
       false, 3, {"%D/scans/neutral.markers.json: the neutral's markers match 0 template markers"}},
      {"malformed markers file",
       [](const std::string& d, json&) { spit(d + "/scans/AU01_R.markers.json", R"({"markers": {"mk_forehead_C": [1, 2]}})"); },
       false, 4, {"%D/scans/AU01_R.markers.json: markers.mk_forehead_C: expected [x, y, z]"}},
      {"duplicate marker name",
       [](const std::string& d, json&) {
         spit(d + "/scans/AU01_R.markers.json", R"({"markers": {"mk_a": [1, 2, 3], "mk_a": [1, 2, 3]}})");
       },
       false, 4, {"%D/scans/AU01_R.markers.json: duplicate key 'mk_a' in markers"}},
      {"template without faces",
       [](const std::string& d, json&) {
         std::istringstream in(slurp(d + "/template.obj"));
         std::string line, out;
         while (std::getline(in, line))
           if (line.rfind("f ", 0) != 0) out += line + "\n";
         spit(d + "/template.obj", out);
       },
       false, 4, {"%D/template.obj: no faces"}},
      {"truncated template OBJ (cut inside the last face)",
       [](const std::string& d, json&) {
         const std::string s = slurp(d + "/template.obj");
         const size_t f = s.rfind("\nf ") + 3;                        // the last face's first index
         const size_t cut = s.find(' ', s.find(' ', f) + 1);           // after its second index
         spit(d + "/template.obj", s.substr(0, cut));
       },
       false, 4, {"%D/template.obj: line ", "a face with 2 vertices"}},
      {"template face index out of range",
       [](const std::string& d, json&) {
         std::string s = slurp(d + "/template.obj");
         s += "f 1 2 9999\n";
         spit(d + "/template.obj", s);
       },
       false, 4, {"%D/template.obj: line ", "face index 9999 out of range"}},
  };
  ASSERT_GE(cases.size(), 20u);
  for (const Case& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string d = make_small_session();
    json j = io::read_json(session_path(d));
    c.breakit(d, j);
    if (c.keep_session_file) spit(session_path(d), j.dump(1));
    const Result r = run("info " + session_path(d), d + "/err.txt");
    check(c, r, d);
    fs::remove_all(d);
  }
}

TEST(BrokenInputs, JsonErrorsCarryTheCodeAndKind) {
  const std::string d = make_small_session();
  json j = io::read_json(session_path(d));
  j["units"] = "furlongs";
  spit(session_path(d), j.dump());
  const Result r = run("info --json-errors " + session_path(d), d + "/err.txt");
  EXPECT_EQ(r.code, 3);
  const json e = json::parse(r.err);
  EXPECT_EQ(e["error"]["code"], 3);
  EXPECT_EQ(e["error"]["kind"], "invalid_input");
  EXPECT_NE(e["error"]["message"].get<std::string>().find("units: unknown units 'furlongs'"), std::string::npos) << r.err;
  fs::remove_all(d);
}

TEST(BrokenInputs, NonManifoldTemplateIsReported) {
  const std::string d = make_small_session();
  // A fin: one more face on an edge that two faces of the template already share.
  ASSERT_TRUE(test::add_fin_to_template(d + "/template.obj"));
  const Result r = run("info " + session_path(d), d + "/err.txt");
  EXPECT_EQ(r.signal, 0);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("looks wrong:"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("the template is not a manifold surface (") , std::string::npos) << r.out;
  EXPECT_NE(r.out.find("1 non-manifold edges"), std::string::npos) << r.out;
  fs::remove_all(d);
}

TEST(BrokenInputs, ThreadOptionsAsDocumented) {
  const std::string d = make_small_session();
  for (const char* opt : {"-j 1", "--threads 2", "--threads=1"}) {
    const Result r = run(std::string("info ") + opt + " " + session_path(d), d + "/err.txt");
    EXPECT_EQ(r.code, 0) << opt << ": " << r.err;
    EXPECT_NE(r.out.find("captures (3)"), std::string::npos) << opt;
  }
  const Result bad = run("info --threads many " + session_path(d), d + "/err.txt");
  EXPECT_EQ(bad.code, 2) << bad.err;
  EXPECT_NE(bad.err.find("--threads: expected a whole number, got 'many'"), std::string::npos) << bad.err;
  fs::remove_all(d);
}
