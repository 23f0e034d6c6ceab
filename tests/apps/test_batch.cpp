// superpose batch end to end: a tiny good actor (ict-demo's neutral and three scans), a session whose scan
// is truncated (the child fit fails) and a folder of scans without a neutral (init fails in the batch);
// the good one finishes, both broken ones are reported, and the rerun skips the finished one; the same
// content under other paths or another layout is still skipped, a changed marker file or option refits.
#include "commands.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/io/json_util.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <sys/wait.h>

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

int run(const std::string& cmd) {
  const int st = std::system(cmd.c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

// summary.csv rows by actor: the fields in order (no quoted commas in these tests but the error field).
std::map<std::string, std::vector<std::string>> read_summary(const fs::path& csv) {
  std::map<std::string, std::vector<std::string>> rows;
  std::istringstream in(superpose::io::read_file(csv.string()));
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "actor,input,status,captures,worst_corrected_rms_mm,worst_capture,flags,seconds,exit_code,error");
  while (std::getline(in, line)) {
    std::vector<std::string> f;
    std::string cur;
    bool quoted = false;
    for (char c : line) {
      if (c == '"') quoted = !quoted;
      else if (c == ',' && !quoted) { f.push_back(cur); cur.clear(); }
      else cur += c;
    }
    f.push_back(cur);
    rows[f[0]] = f;
  }
  return rows;
}

}  // namespace

TEST(Batch, BrokenActorsReportedGoodFinishedRerunSkips) {
  const fs::path t = fs::temp_directory_path() / "superpose_test_batch";
  fs::remove_all(t);
  fs::create_directories(t);
  const fs::path ds = fs::path(SUPERPOSE_DATASETS) / "ict-demo";

  // good/session.json: ict-demo with three captures, paths into the dataset.
  json s = superpose::io::read_json((ds / "session.json").string());
  auto abs = [&](const std::string& p) { return (ds / p).string(); };
  s["template"]["mesh"] = abs(s["template"]["mesh"]);
  s["template"]["markers"] = abs(s["template"]["markers"]);
  s["neutral"]["mesh"] = abs(s["neutral"]["mesh"]);
  s["neutral"]["markers"] = abs(s["neutral"]["markers"]);
  json scans = json::array();
  for (auto sc : s["scans"]) {
    const std::string n = sc["name"];
    if (n != "AU01_L" && n != "AU01_R" && n != "AU01_L+AU01_R") continue;
    sc["mesh"] = abs(sc["mesh"]);
    sc["markers"] = abs(sc["markers"]);
    scans.push_back(sc);
  }
  s["scans"] = scans;
  s["shapes"] = json::array({{{"name", "AU01_L"}, {"label", "Inner Brow Raiser Left"}},
                             {{"name", "AU01_R"}, {"label", "Inner Brow Raiser Right"}}});
  s["correctives"] = json::array({json::array({"AU01_L", "AU01_R"})});
  fs::create_directories(t / "good");
  superpose::io::write_json((t / "good" / "session.json").string(), s);

  // broken/session.json: the same with AU01_R's scan cut in half.
  fs::create_directories(t / "broken");
  const std::string ply = superpose::io::read_file((ds / "scans" / "AU01_R.ply").string());
  superpose::io::write_text_atomic((t / "broken" / "AU01_R.ply").string(), ply.substr(0, ply.size() / 2));
  json b = s;
  for (auto& sc : b["scans"])
    if (sc["name"] == "AU01_R") sc["mesh"] = (t / "broken" / "AU01_R.ply").string();
  superpose::io::write_json((t / "broken" / "session.json").string(), b);

  // noneutral/: a folder of scans without a neutral.
  fs::create_directories(t / "noneutral");
  fs::copy_file(ds / "scans" / "AU01_L.ply", t / "noneutral" / "AU01_L.ply");
  fs::copy_file(ds / "scans" / "AU01_L.markers.json", t / "noneutral" / "AU01_L.markers.json");

  const fs::path out = t / "out";
  auto batch = [&](const std::string& extra) {
    return std::string(SUPERPOSE_BINARY) + " batch " + (t / "good" / "session.json").string() + " " + (t / "broken").string() +
           " " + (t / "noneutral").string() + " --template " + abs("template.obj") + " --template-markers " +
           abs("template.markers.json") + " -o " + out.string() + " --jobs 2 -q" + extra + " > " + (t / "batch1.txt").string() +
           " 2>&1";
  };
  const std::string cmd = batch("");
  ASSERT_EQ(run(cmd), 6) << superpose::io::read_file((t / "batch1.txt").string());
  auto rows = read_summary(out / "summary.csv");
  ASSERT_EQ(rows.size(), 3u);
  ASSERT_TRUE(rows.count("good") && rows.count("broken") && rows.count("noneutral"));
  EXPECT_EQ(rows["good"][2], "ok") << superpose::io::read_file((out / "logs" / "good.log").string());
  EXPECT_EQ(rows["good"][3], "3");
  const double worst = std::stod(rows["good"][4]);
  EXPECT_GT(worst, 0.0);
  EXPECT_LT(worst, 1.0);  // mm; the three captures fit to about 0.1 mm
  EXPECT_EQ(rows["broken"][2], "failed");
  EXPECT_NE(rows["broken"][9].find("AU01_R.ply"), std::string::npos) << rows["broken"][9];
  EXPECT_NE(rows["broken"][8], "0");
  EXPECT_EQ(rows["noneutral"][2], "failed");
  EXPECT_NE(rows["noneutral"][9].find("no neutral scan"), std::string::npos) << rows["noneutral"][9];
  EXPECT_TRUE(fs::is_regular_file(out / "good" / "rig.json"));
  ASSERT_TRUE(fs::is_regular_file(out / "good" / ".superpose-input-hash"));
  {
    // The record beside the rig: the hash, then what it is of (results version, options, files).
    const std::string rec = superpose::io::read_file((out / "good" / ".superpose-input-hash").string());
    EXPECT_NE(rec.find("\nresults_version\t"), std::string::npos) << rec;
    EXPECT_NE(rec.find("\noption pose_refinement\ton\n"), std::string::npos) << rec;
    EXPECT_NE(rec.find("\noption corrective_sweeps\t3\n"), std::string::npos) << rec;
    EXPECT_NE(rec.find("\noption joint_refinement\toff\n"), std::string::npos) << rec;
    EXPECT_NE(rec.find("\nscan AU01_L markers\t.json "), std::string::npos) << rec;
  }
  EXPECT_FALSE(fs::exists(out / "broken" / "rig.json"));
  const std::string html = superpose::io::read_file((out / "summary.html").string());
  EXPECT_NE(html.find("<tr class=\"failed\"><td>broken"), std::string::npos);
  EXPECT_NE(html.find("good/rig.json"), std::string::npos);
  auto rig_time = fs::last_write_time(out / "good" / "rig.json");

  // Rerun: the good actor is skipped (rig untouched, quick), the broken ones fail again.
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(run(cmd), 6) << superpose::io::read_file((t / "batch1.txt").string());
  const double rerun_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  rows = read_summary(out / "summary.csv");
  EXPECT_EQ(rows["good"][2], "skipped");
  EXPECT_EQ(rows["good"][3], "3");
  EXPECT_EQ(std::stod(rows["good"][4]), worst);
  EXPECT_EQ(rows["broken"][2], "failed");
  EXPECT_EQ(fs::last_write_time(out / "good" / "rig.json"), rig_time);
  EXPECT_LT(rerun_s, 15.0);

  // Same content elsewhere: the session rewritten with another layout and AU01_L's markers read from a
  // copy in another folder. Neither the session's bytes nor paths are hashed: still skipped.
  const fs::path moved = t / "moved" / "AU01_L.markers.json";
  fs::create_directories(moved.parent_path());
  fs::copy_file(ds / "scans" / "AU01_L.markers.json", moved);
  for (auto& sc : s["scans"])
    if (sc["name"] == "AU01_L") sc["markers"] = moved.string();
  superpose::io::write_text_atomic((t / "good" / "session.json").string(), s.dump(7) + "\n\n");
  ASSERT_EQ(run(cmd), 6) << superpose::io::read_file((t / "batch1.txt").string());
  rows = read_summary(out / "summary.csv");
  EXPECT_EQ(rows["good"][2], "skipped") << rows["good"][6];
  EXPECT_EQ(fs::last_write_time(out / "good" / "rig.json"), rig_time);

  // A changed input is refitted, and the summary says which: one marker of AU01_L moved by 0.01 mm.
  json mk = superpose::io::read_json(moved.string());
  mk["markers"].begin().value()[0] = mk["markers"].begin().value()[0].get<double>() + 0.01;
  superpose::io::write_json(moved.string(), mk);
  ASSERT_EQ(run(cmd), 6) << superpose::io::read_file((t / "batch1.txt").string());
  rows = read_summary(out / "summary.csv");
  EXPECT_EQ(rows["good"][2], "ok");
  EXPECT_NE(rows["good"][6].find("refitted: changed since the last fit: scan AU01_L markers"), std::string::npos) << rows["good"][6];
  EXPECT_NE(fs::last_write_time(out / "good" / "rig.json"), rig_time);
  rig_time = fs::last_write_time(out / "good" / "rig.json");

  // A changed option is refitted (its default is part of the record), then skipped when given again.
  ASSERT_EQ(run(batch(" --no-pose-refinement")), 6) << superpose::io::read_file((t / "batch1.txt").string());
  rows = read_summary(out / "summary.csv");
  EXPECT_EQ(rows["good"][2], "ok");
  EXPECT_NE(rows["good"][6].find("option pose_refinement"), std::string::npos) << rows["good"][6];
  EXPECT_NE(fs::last_write_time(out / "good" / "rig.json"), rig_time);
  ASSERT_EQ(run(batch(" --no-pose-refinement")), 6) << superpose::io::read_file((t / "batch1.txt").string());
  rows = read_summary(out / "summary.csv");
  EXPECT_EQ(rows["good"][2], "skipped");
  // --keep-stray-motion reaches each fit: refitted for the option, and its rig records it.
  EXPECT_TRUE(superpose::io::read_json((out / "good" / "rig.json").string())["fit"].value("stray_motion_refit", false));
  ASSERT_EQ(run(batch(" --no-pose-refinement --keep-stray-motion")), 6) << superpose::io::read_file((t / "batch1.txt").string());
  rows = read_summary(out / "summary.csv");
  EXPECT_EQ(rows["good"][2], "ok");
  EXPECT_NE(rows["good"][6].find("option stray_motion_refit"), std::string::npos) << rows["good"][6];
  const json kept = superpose::io::read_json((out / "good" / "rig.json").string())["fit"];
  EXPECT_FALSE(kept.value("stray_motion_refit", true));
  EXPECT_TRUE(kept["stray_motion_refits"].empty());

  // Bad command lines.
  EXPECT_EQ(run(std::string(SUPERPOSE_BINARY) + " batch " + (t / "good").string() + " > /dev/null 2>&1"), 2);  // no -o
  EXPECT_EQ(run(std::string(SUPERPOSE_BINARY) + " batch -o " + out.string() + " > /dev/null 2>&1"), 2);       // no actor
  EXPECT_EQ(run(batch(" --symmetry -1")), 2);  // bad weight, refused before any fit
  EXPECT_EQ(run(batch(" --corrective-sweeps 0")), 2);
  fs::remove_all(t);
}

// The hook for `fit FOLDER`: a session file is returned as is, a folder with session.json gives it, a folder of
// scans gets a session built beside the output folder, and without --template that is a usage error.
TEST(Batch, SessionFromFolderIfNeeded) {
  using namespace superpose::app;
  const fs::path t = fs::temp_directory_path() / "superpose_test_fit_folder";
  fs::remove_all(t);
  fs::create_directories(t / "scans");
  const fs::path ds = fs::path(SUPERPOSE_DATASETS) / "ict-demo";
  for (const char* f : {"neutral.ply", "neutral.markers.json", "AU01_L.ply", "AU01_L.markers.json"})
    fs::copy_file(ds / "scans" / f, t / "scans" / f);
  std::vector<std::string> notes;
  Args a;
  a.options["out"] = (t / "rig").string();
  EXPECT_EQ(session_from_folder_if_needed((ds / "session.json").string(), a, notes), (ds / "session.json").string());
  EXPECT_TRUE(notes.empty());
  EXPECT_EQ(session_from_folder_if_needed(ds.string(), a, notes), (ds / "session.json").string());
  EXPECT_EQ(notes.size(), 1u);
  EXPECT_THROW(session_from_folder_if_needed((t / "scans").string(), a, notes), UsageError);
  a.options["template"] = (ds / "template.obj").string();
  a.options["template-markers"] = (ds / "template.markers.json").string();
  notes.clear();
  const std::string p = session_from_folder_if_needed((t / "scans").string(), a, notes);
  EXPECT_EQ(fs::path(p), t / ".rig.init" / "session.json");
  const superpose::Session s = superpose::io::read_session(p);
  ASSERT_EQ(s.scans.size(), 1u);
  EXPECT_EQ(s.scans[0].name, "AU01_L");
  EXPECT_EQ(s.units, superpose::Units::mm);
  ASSERT_FALSE(notes.empty());
  EXPECT_NE(notes[0].find("no session.json"), std::string::npos) << notes[0];
  fs::remove_all(t);
}
