// init_session: capture names, the three marker formats, units, and ict-demo's session rebuilt from its scans.
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/markers_io.hpp"
#include "superpose/io/session_init.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/errors.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <map>
#include <set>

namespace fs = std::filesystem;
using namespace superpose;

namespace {

struct TempDir {
  fs::path path;
  TempDir() {
    path = fs::temp_directory_path() / ("superpose_init_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

void touch(const fs::path& p, const std::string& text = "x") { io::write_text_atomic(p.string(), text); }

}  // namespace

TEST(SessionInit, CaptureNames) {
  EXPECT_EQ(io::parse_capture_name("AU12_L"), (std::vector<std::string>{"AU12_L"}));
  EXPECT_EQ(io::parse_capture_name("au1_l + AU01_r"), (std::vector<std::string>{"AU01_L", "AU01_R"}));
  EXPECT_EQ(io::parse_capture_name("AU09+AU04_L+AU04_R"), (std::vector<std::string>{"AU09", "AU04_L", "AU04_R"}));
  EXPECT_TRUE(io::parse_capture_name("smile").empty());
  EXPECT_TRUE(io::parse_capture_name("AU01_L+smile").empty());
  EXPECT_TRUE(io::parse_capture_name("AU01_L+au01_l").empty());  // a repeated member
  EXPECT_TRUE(io::is_neutral_name("Neutral"));
  EXPECT_TRUE(io::is_neutral_name("REST"));
  EXPECT_TRUE(io::is_neutral_name("default"));
  EXPECT_FALSE(io::is_neutral_name("neutral2"));
}

TEST(SessionInit, PointListFormats) {
  const MarkerSet csv = io::parse_point_list("# exported\nname,x,y,z\nmk_a, 1, 2, 3\nmk_b,4.5,-5,6e1\n", "a.csv");
  ASSERT_EQ(csv.size(), 2u);
  EXPECT_DOUBLE_EQ(csv.at("mk_b").z(), 60.0);
  EXPECT_DOUBLE_EQ(csv.at("mk_a").y(), 2.0);
  const MarkerSet ws = io::parse_point_list("mk_a 1 2 3\r\n\n\tmk_b\t4 5 6\n", "a.txt");
  ASSERT_EQ(ws.size(), 2u);
  EXPECT_DOUBLE_EQ(ws.at("mk_b").x(), 4.0);
  const MarkerSet semi = io::parse_point_list("mk_a;1;2;3\n", "a.csv");
  EXPECT_DOUBLE_EQ(semi.at("mk_a").z(), 3.0);

  std::string e = error_of([] { io::parse_point_list("mk_a 1 2 3\nmk_b 1 2\n", "s.txt"); });
  EXPECT_NE(e.find("s.txt:2"), std::string::npos) << e;
  EXPECT_NE(e.find("4 fields"), std::string::npos) << e;
  e = error_of([] { io::parse_point_list("mk_a 1 2 3\nmk_b 1 two 3\n", "s.txt"); });
  EXPECT_NE(e.find("s.txt:2"), std::string::npos) << e;
  EXPECT_NE(e.find("'two'"), std::string::npos) << e;
  e = error_of([] { io::parse_point_list("mk_a 1 2 nan\n", "s.txt"); });
  EXPECT_NE(e.find("not a finite number"), std::string::npos) << e;
  e = error_of([] { io::parse_point_list("mk_a 1 2 3\nmk_a 4 5 6\n", "s.txt"); });
  EXPECT_NE(e.find("s.txt:2: marker 'mk_a' appears twice"), std::string::npos) << e;
  e = error_of([] { io::parse_point_list("# nothing\n", "s.txt"); });
  EXPECT_NE(e.find("no markers"), std::string::npos) << e;
}

TEST(SessionInit, PickedPointsFormat) {
  const std::string good = R"(<!DOCTYPE PickedPoints>
<PickedPoints>
 <DocumentData><DateTime time="1" date="2"/></DocumentData>
 <point x="1.5" y="2" z="-3" active="1" name="mk_a"/>
 <point active='1' name='mk_b' x='4' y='5' z='6' />
 <point x="9" y="9" z="9" active="0" name="unticked"/>
</PickedPoints>)";
  const MarkerSet m = io::parse_picked_points(good, "n.pp");
  ASSERT_EQ(m.size(), 2u);
  EXPECT_DOUBLE_EQ(m.at("mk_a").x(), 1.5);
  EXPECT_DOUBLE_EQ(m.at("mk_b").z(), 6.0);
  EXPECT_EQ(m.count("unticked"), 0u);

  std::string e = error_of([] { io::parse_picked_points("<PickedPoints>\n<point x=\"1\" y=\"2\" name=\"a\"/>\n</PickedPoints>", "n.pp"); });
  EXPECT_NE(e.find("n.pp:2"), std::string::npos) << e;
  EXPECT_NE(e.find("'z'"), std::string::npos) << e;
  e = error_of([] { io::parse_picked_points("<PickedPoints>\n\n<point x=\"1\" y=\"b\" z=\"3\" name=\"a\"/></PickedPoints>", "n.pp"); });
  EXPECT_NE(e.find("n.pp:3"), std::string::npos) << e;
  EXPECT_NE(e.find("not a finite number"), std::string::npos) << e;
  e = error_of([] { io::parse_picked_points("<points><point x=\"1\" y=\"2\" z=\"3\" name=\"a\"/></points>", "n.pp"); });
  EXPECT_NE(e.find("not a MeshLab picked-points file"), std::string::npos) << e;
  e = error_of([] { io::parse_picked_points("<PickedPoints><point x=\"1\" y=\"2\" z=\"3\" name=\"a\"", "n.pp"); });
  EXPECT_NE(e.find("not closed"), std::string::npos) << e;
}

TEST(SessionInit, UnitsFromMarkerSpread) {
  auto head = [](double scale) {
    MarkerSet m;
    m["mk_forehead"] = Eigen::Vector3d(0, 90, 0) * scale;
    m["chin"] = Eigen::Vector3d(0, -80, 10) * scale;
    m["mk_temple_L"] = Eigen::Vector3d(70, 40, -40) * scale;
    return m;
  };
  double spread = 0;
  EXPECT_EQ(io::guess_units(head(1.0), 180, &spread), Units::mm);
  EXPECT_NEAR(spread, std::sqrt(170.0 * 170 + 100), 1e-9);
  EXPECT_EQ(io::guess_units(head(0.1)), Units::cm);
  EXPECT_EQ(io::guess_units(head(0.001)), Units::m);
  EXPECT_EQ(io::guess_units(MarkerSet{}), Units::mm);
}

// ict-demo's scans alone (no session.json) give back its session.
TEST(SessionInit, ReproducesIctDemoSession) {
  TempDir t;
  const fs::path ds = fs::path(SUPERPOSE_DATASETS) / "ict-demo";
  fs::create_directories(t.path / "scans");
  for (const auto& e : fs::directory_iterator(ds / "scans")) fs::copy_file(e.path(), t.path / "scans" / e.path().filename());
  fs::copy_file(ds / "template.obj", t.path / "template.obj");
  fs::copy_file(ds / "template.markers.json", t.path / "template.markers.json");
  io::InitOptions opt;
  opt.session_folder = t.path.string();
  opt.name = "ict-demo";
  io::InitReport rep;
  const Session built = io::init_session((t.path / "scans").string(), (t.path / "template.obj").string(),
                                         (t.path / "template.markers.json").string(), opt, &rep);
  const std::string out = (t.path / "session.json").string();
  io::write_session(out, built);
  const Session got = io::read_session(out);
  const Session want = io::read_session((ds / "session.json").string());

  EXPECT_EQ(got.units, want.units);
  EXPECT_TRUE(rep.units_guessed);
  EXPECT_GT(rep.marker_spread, 100.0);
  EXPECT_LT(rep.marker_spread, 300.0);
  std::map<std::string, Activations> ga, wa;
  for (const auto& s : got.scans) ga[s.name] = s.activations;
  for (const auto& s : want.scans) wa[s.name] = s.activations;
  EXPECT_EQ(ga, wa);
  EXPECT_EQ(std::set<std::vector<std::string>>(got.correctives.begin(), got.correctives.end()),
            std::set<std::vector<std::string>>(want.correctives.begin(), want.correctives.end()));
  EXPECT_EQ(got.correctives.size(), want.correctives.size());
  std::set<std::string> gs, ws;
  for (const auto& d : got.shapes) gs.insert(d.name + "|" + d.label);
  for (const auto& d : want.shapes) ws.insert(d.name + "|" + d.label);
  EXPECT_EQ(gs, ws);
  EXPECT_EQ(got.shapes.front().name, "AU01_L");
  EXPECT_EQ(got.shapes.back().name, "AU43_R");  // FACS code order
  EXPECT_EQ(fs::path(got.neutral.mesh_path).filename(), "neutral.ply");
  EXPECT_TRUE(rep.needs_activations.empty());
  EXPECT_TRUE(rep.converted_markers.empty());
}

// Mixed case, spaces around '+', an unknown name, CSV and .pp markers, metres, another neutral name.
TEST(SessionInit, MixedFolder) {
  TempDir t;
  const fs::path f = t.path / "scans";
  fs::create_directories(f);
  touch(f / "Rest.obj");
  touch(f / "Rest.pp", "<PickedPoints>\n<point name=\"mk_a\" x=\"0\" y=\"0.09\" z=\"0\"/>\n"
                       "<point name=\"chin\" x=\"0\" y=\"-0.08\" z=\"0\"/>\n<point name=\"mk_b\" x=\"0.07\" y=\"0\" z=\"0\"/>\n</PickedPoints>\n");
  touch(f / "au12_l.ply");
  touch(f / "au12_l.csv", "name,x,y,z\nmk_a,0,0.09,0\nmk_b,0.07,0,0\n");
  touch(f / "AU12_R.ply");
  touch(f / "AU12_R.markers.json", R"({"markers": {"mk_a": [0, 0.09, 0], "mk_b": [0.07, 0, 0]}})");
  touch(f / "AU12_R.txt", "ignored 1 2 3\n");
  touch(f / "AU12_L + au12_r.ply");
  touch(f / "AU12_L + au12_r.txt", "mk_a 0 0.09 0\nmk_b 0.07 0 0\n");
  touch(f / "smile.obj");
  touch(f / "smile.markers.json", R"({"markers": {"mk_a": [0, 0.09, 0], "mk_b": [0.07, 0, 0]}})");
  touch(t.path / "t.obj");
  touch(t.path / "t.markers.json", "{}");
  io::InitReport rep;
  const Session s = io::init_session(f.string(), (t.path / "t.obj").string(), (t.path / "t.markers.json").string(), {}, &rep);
  EXPECT_EQ(s.units, Units::m);
  EXPECT_EQ(s.name, t.path.filename().string());  // a folder called scans: named after its parent
  ASSERT_EQ(s.scans.size(), 3u);
  EXPECT_EQ(s.scans[0].name, "AU12_L");
  EXPECT_EQ(s.scans[1].name, "AU12_R");
  EXPECT_EQ(s.scans[2].name, "AU12_L+AU12_R");
  EXPECT_EQ(s.scans[2].activations, (Activations{{"AU12_L", 1.0}, {"AU12_R", 1.0}}));
  ASSERT_EQ(s.correctives.size(), 1u);
  EXPECT_EQ(s.correctives[0], (std::vector<std::string>{"AU12_L", "AU12_R"}));
  EXPECT_EQ(fs::path(s.neutral.mesh_path).filename(), "Rest.obj");
  ASSERT_EQ(rep.needs_activations.size(), 1u);
  EXPECT_EQ(rep.needs_activations[0].file, "smile.obj");
  EXPECT_FALSE(rep.needs_activations[0].suggestions.empty());
  // Rest.pp, au12_l.csv and the .txt list were converted to JSON markers; AU12_R.markers.json is used as is.
  EXPECT_EQ(rep.converted_markers.size(), 3u);
  EXPECT_EQ(fs::path(s.scans[1].markers_path).filename(), "AU12_R.markers.json");
  const MarkerSet conv = io::read_markers(s.neutral.markers_path);
  EXPECT_DOUBLE_EQ(conv.at("chin").y(), -0.08);
  std::string all;
  for (const auto& a : rep.assumptions) all += a + "\n";
  EXPECT_NE(all.find("units: m, guessed"), std::string::npos) << all;
  EXPECT_NE(all.find("Rest.obj: taken as the neutral"), std::string::npos) << all;
  EXPECT_NE(all.find("ignored: AU12_R.txt"), std::string::npos) << all;
  EXPECT_NE(all.find("smile.obj: not a FACS name"), std::string::npos) << all;
  // The written session reads back.
  io::write_session((f / "session.json").string(), s);
  const Session back = io::read_session((f / "session.json").string());
  EXPECT_EQ(back.scans.size(), 3u);
  EXPECT_EQ(back.units, Units::m);
}

TEST(SessionInit, ProblemsListedTogether) {
  TempDir t;
  const fs::path f = t.path / "scans";
  fs::create_directories(f);
  touch(f / "AU01_L.ply");
  touch(f / "au01_l.obj");
  touch(f / "au01_l.markers.json", R"({"markers": {"mk_a": [0, 90, 0]}})");
  const std::string e = error_of([&] { io::init_session(f.string(), (t.path / "t.obj").string(), (t.path / "t.json").string()); });
  EXPECT_NE(e.find("no neutral scan"), std::string::npos) << e;
  EXPECT_NE(e.find("names the same capture 'AU01_L'"), std::string::npos) << e;
  EXPECT_NE(e.find("AU01_L.ply: no markers beside it"), std::string::npos) << e;
  EXPECT_NE(e.find("template file does not exist"), std::string::npos) << e;
  EXPECT_NE(error_of([&] { io::init_session((t.path / "nope").string(), "t.obj", "t.json"); }).find("not a folder"), std::string::npos);
}
