// The validation report: json/csv/html content read back, and report.html opened in headless Chromium.
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/render.hpp"
#include "superpose/io/report.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <regex>
#include <sstream>

using namespace superpose;

namespace {

io::ReportStats stats(double rms) {
  io::ReportStats s;
  s.count = 100;
  s.mean_mm = 0.8 * rms;
  s.rms_mm = rms;
  s.p95_mm = 2 * rms;
  s.max_mm = 3 * rms;
  return s;
}

io::ReportImage render_image(double radius, int w, int h, const Eigen::Vector3d& colour) {
  const Mesh m = test::make_sphere(radius, 2);
  const io::Camera cam = io::frame_points(m.V, Eigen::Vector3d(0.3, 0.2, 1), Eigen::Vector3d::UnitY(),
                                          io::Camera::Projection::perspective, static_cast<double>(w) / h);
  io::RenderOptions o;
  o.width = w;
  o.height = h;
  o.base_colour = colour;
  const io::Image im = io::render_mesh(m.V, m.F, RowMatrix3d(), RowMatrix3d(), cam, o);
  return {"sphere " + std::to_string(radius), io::encode_png(im), im.width, im.height};
}

io::Report sample_report() {
  io::Report r;
  r.session = "s/session.json";
  r.rig = "rig/";
  r.rule = "product";
  r.colour_max_mm = 1.0;
  io::ColourScale scale;
  const io::Image bar = io::colour_bar(scale, 120);
  r.colour_bar = io::ReportImage{"bar", io::encode_png(bar), bar.width, bar.height};
  r.unseen = render_image(6.0, 140, 100, Eigen::Vector3d(0.86, 0.18, 0.15));
  const char* names[] = {"AU01_L", "AU01_L+AU01_R", "AU12_L, \"odd\" name"};
  const double rms[] = {0.2, 0.9, 0.5};
  for (int i = 0; i < 3; ++i) {
    io::ReportCapture c;
    c.name = names[i];
    c.activations = {{"AU01_L", 1.0}};
    if (i == 1) c.activations["AU01_R"] = 0.5;
    c.correctives_active = i == 1;
    c.rig_to_scan = stats(rms[i]);
    c.scan_to_rig = stats(rms[i] * 1.1);
    c.rig_to_scan_pure = stats(rms[i] * 1.5);
    c.scan_to_rig_pure = stats(rms[i] * 1.6);
    c.coverage = 0.9;
    c.coverage_pure = 0.85;
    c.scan_missed = 0.01 * (i + 1);
    c.scan_missed_pure = i == 0 ? std::nan("") : 0.1 * (i + 1);
    c.regions.push_back({"brows", stats(rms[i]), stats(rms[i] * 2), 0.95});
    c.alignment.rms_mm = 0.12;
    c.alignment.stop = "converged";
    if (i == 2) c.alignment.flags.push_back("few inliers");
    if (i == 1) c.threshold_violations.push_back("rig->scan RMS 0.900 mm > 0.500 mm");
    c.images.push_back(render_image(5.0 + i, 150, 110, Eigen::Vector3d(0.8, 0.3, 0.2)));
    c.images.push_back(render_image(4.0, 90, 130, Eigen::Vector3d(0.7, 0.7, 0.7)));
    r.captures.push_back(c);
  }
  r.captures[0].rig_to_scan_pure.count = 0;  // no data: written as null
  r.captures[0].rig_to_scan_pure.rms_mm = std::nan("");
  r.interference_suggestions = {"AU12_L+AU15_L: 0.8 mm over the overlap <declare it>"};
  r.options = {{"max_distance_mm", 10.0}};
  r.versions = {{"superpose", "0.1.0"}};
  r.summary = {{"captures", 3}};
  return r;
}

std::string run(const std::string& cmd) {
  std::string out;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return out;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) out.append(buf, n);
  pclose(p);
  return out;
}

std::string chromium_command() {
  for (const char* c : {"/usr/bin/chromium", "/usr/bin/chromium-browser"})
    if (std::filesystem::exists(c)) return c;
  return "";
}

}  // namespace

TEST(Report, Base64KnownVectors) {
  auto b = [](const std::string& s) { return io::base64_encode(std::vector<std::uint8_t>(s.begin(), s.end())); };
  EXPECT_EQ(b(""), "");
  EXPECT_EQ(b("f"), "Zg==");
  EXPECT_EQ(b("fo"), "Zm8=");
  EXPECT_EQ(b("foo"), "Zm9v");
  EXPECT_EQ(b("foobar"), "Zm9vYmFy");
  EXPECT_EQ(io::base64_encode({0xff, 0xfe, 0x00}), "//4A");
}

TEST(Report, WorstFirstOrdersByRmsWithNoDataFirst) {
  io::Report r = sample_report();
  EXPECT_EQ(io::worst_first(r), (std::vector<int>{1, 2, 0}));
  r.captures[0].rig_to_scan.count = 0;
  EXPECT_EQ(io::worst_first(r), (std::vector<int>{0, 1, 2}));
}

TEST(Report, JsonAndCsvReadBack) {
  const io::Report r = sample_report();
  const std::string dir = test::temp_dir("report");
  io::write_report(dir, r);
  const auto j = io::read_json(dir + "/report.json");
  EXPECT_EQ(j.at("schema"), io::kReportSchema);
  ASSERT_EQ(j.at("captures").size(), 3u);
  const auto& c1 = j["captures"][1];
  EXPECT_EQ(c1.at("name"), "AU01_L+AU01_R");
  EXPECT_DOUBLE_EQ(c1.at("rig_to_scan").at("rms_mm").get<double>(), 0.9);
  EXPECT_DOUBLE_EQ(c1.at("rig_to_scan_pure").at("p95_mm").get<double>(), 2 * 0.9 * 1.5);
  EXPECT_DOUBLE_EQ(c1.at("activations").at("AU01_R").get<double>(), 0.5);
  EXPECT_EQ(c1.at("threshold_violations").size(), 1u);
  EXPECT_DOUBLE_EQ(c1.at("regions").at("brows").at("coverage").get<double>(), 0.95);
  EXPECT_TRUE(j["captures"][0].at("rig_to_scan_pure").at("rms_mm").is_null());
  EXPECT_EQ(j["captures"][0].at("rig_to_scan_pure").at("count"), 0);
  EXPECT_EQ(j["captures"][2].at("alignment").at("flags")[0], "few inliers");
  EXPECT_EQ(j.at("interference_suggestions").size(), 1u);
  EXPECT_EQ(j["captures"][0].at("images").size(), 2u);
  EXPECT_EQ(j["captures"][0]["images"][0].at("width"), 150);
  EXPECT_DOUBLE_EQ(c1.at("scan_missed").get<double>(), 0.02);
  EXPECT_DOUBLE_EQ(c1.at("scan_missed_pure").get<double>(), 0.2);
  EXPECT_TRUE(j["captures"][0].at("scan_missed_pure").is_null());  // no data
  EXPECT_DOUBLE_EQ(j.at("miss_mm").get<double>(), 1.0);

  const std::string csv = io::read_file(dir + "/report.csv");
  std::istringstream in(csv);
  std::vector<std::string> lines;
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 4u);  // header + one row per capture
  EXPECT_EQ(lines[0].rfind("capture,n_active,activations,rig_to_scan_rms_mm", 0), 0u);
  EXPECT_NE(lines[0].find(",brows_rms_mm"), std::string::npos);
  EXPECT_NE(lines[0].find(",coverage,coverage_pure,scan_missed,scan_missed_pure,"), std::string::npos);
  EXPECT_NE(lines[2].find(",0.9000,0.8500,0.0200,0.2000,"), std::string::npos) << lines[2];
  EXPECT_NE(lines[1].find(",0.9000,0.8500,0.0100,,"), std::string::npos) << lines[1];  // no data: empty
  EXPECT_EQ(lines[2].rfind("AU01_L+AU01_R,2,AU01_L=1;AU01_R=0.5,0.9000,1.8000,2.7000", 0), 0u) << lines[2];
  EXPECT_EQ(lines[3].rfind("\"AU12_L, \"\"odd\"\" name\",", 0), 0u) << lines[3];  // quoted CSV field
  // Every row has as many fields as the header (quoted commas aside).
  auto fields = [](const std::string& l) {
    int n = 1;
    bool q = false;
    for (char c : l) {
      if (c == '"') q = !q;
      else if (c == ',' && !q) ++n;
    }
    return n;
  };
  for (const auto& l : lines) EXPECT_EQ(fields(l), fields(lines[0])) << l;

  const std::string html = io::read_file(dir + "/report.html");
  EXPECT_EQ(html.find("src=\"http"), std::string::npos);  // self-contained
  EXPECT_EQ(html.find("<script"), std::string::npos);
  const auto worst = html.find(">AU01_L+AU01_R</a>"), best = html.find(">AU01_L</a>");
  ASSERT_NE(worst, std::string::npos);
  ASSERT_NE(best, std::string::npos);
  EXPECT_LT(worst, best);  // worst first
  EXPECT_NE(html.find("&lt;declare it&gt;"), std::string::npos);  // escaped
  EXPECT_NE(html.find("scan missed by 1.0 mm"), std::string::npos);
  EXPECT_NE(html.find(">2.0 % missed<"), std::string::npos);
  EXPECT_NE(html.find(">20.0 % missed<"), std::string::npos);
  const std::regex img("<img src=\"data:image/png;base64,");
  EXPECT_EQ(std::distance(std::sregex_iterator(html.begin(), html.end(), img), std::sregex_iterator()), 8);  // unseen skin, colour bar, 2 per capture
}

// report.html opened in headless Chromium: every image decodes at its size and is not blank, and a
// screenshot of the page is not blank.
TEST(Report, OpensInHeadlessChromiumWithEveryImageDecoded) {
  const std::string chromium = chromium_command();
  ASSERT_FALSE(chromium.empty()) << "chromium is not installed (it is in scripts/packages.txt; run scripts/setup.sh)";
  const io::Report r = sample_report();
  const std::string dir = test::temp_dir("report-chromium");
  io::write_report(dir, r);
  // The report carries no script; a copy with a probe appended checks each image after load.
  std::string html = io::read_file(dir + "/report.html");
  const std::string probe = R"(<pre id="probe"></pre><script>
window.addEventListener('load', function () {
  var out = [];
  var imgs = document.getElementsByTagName('img');
  for (var i = 0; i < imgs.length; ++i) {
    var im = imgs[i];
    var c = document.createElement('canvas');
    c.width = im.naturalWidth; c.height = im.naturalHeight;
    var nonwhite = 0;
    if (im.complete && im.naturalWidth > 0) {
      var g = c.getContext('2d');
      g.drawImage(im, 0, 0);
      var d = g.getImageData(0, 0, c.width, c.height).data;
      for (var k = 0; k < d.length; k += 4) if (d[k] < 250 || d[k + 1] < 250 || d[k + 2] < 250) ++nonwhite;
    }
    out.push('IMG ' + im.naturalWidth + ' ' + im.naturalHeight + ' ' + im.width + ' ' + im.height + ' ' + nonwhite);
  }
  document.getElementById('probe').textContent = out.join('\n') + '\nDONE';
});
</script></body>)";
  html.replace(html.rfind("</body>"), 7, probe);
  io::write_text_atomic(dir + "/probe.html", html);
  const std::string flags = " --headless --no-sandbox --disable-gpu --disable-quic --no-first-run"
                            " --disable-background-networking --disable-component-update --disable-sync"
                            " --virtual-time-budget=5000 --user-data-dir=" + dir + "/profile";
  const std::string dom = run("timeout 120 " + chromium + flags + " --dump-dom file://" + dir + "/probe.html 2>/dev/null");
  ASSERT_NE(dom.find("DONE"), std::string::npos) << "chromium printed no probe result:\n" << dom.substr(0, 2000);
  const std::regex line("IMG (\\d+) (\\d+) (\\d+) (\\d+) (\\d+)");
  std::vector<std::array<int, 5>> got;
  for (auto it = std::sregex_iterator(dom.begin(), dom.end(), line); it != std::sregex_iterator(); ++it) {
    std::array<int, 5> v{};
    for (int k = 0; k < 5; ++k) v[static_cast<size_t>(k)] = std::stoi((*it)[k + 1]);
    got.push_back(v);
  }
  // The unseen skin's render, the colour bar, then two images per capture.
  std::vector<std::pair<int, int>> expected = {{r.unseen->width, r.unseen->height}, {r.colour_bar->width, r.colour_bar->height}};
  for (int i : io::worst_first(r))
    for (const auto& im : r.captures[static_cast<size_t>(i)].images) expected.emplace_back(im.width, im.height);
  ASSERT_EQ(got.size(), expected.size());
  for (size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i][0], expected[i].first) << "image " << i << " natural width";
    EXPECT_EQ(got[i][1], expected[i].second) << "image " << i << " natural height";
    EXPECT_EQ(got[i][2], expected[i].first) << "image " << i << " laid-out width";
    EXPECT_EQ(got[i][3], expected[i].second) << "image " << i << " laid-out height";
    EXPECT_GT(got[i][4], expected[i].first * expected[i].second / 20) << "image " << i << " is blank";
  }
  // A screenshot of the report itself.
  const std::string shot = dir + "/shot.png";
  run("timeout 120 " + chromium + flags + " --window-size=900,700 --screenshot=" + shot + " file://" + dir +
      "/report.html >/dev/null 2>&1");
  ASSERT_TRUE(std::filesystem::exists(shot)) << "chromium wrote no screenshot";
  const std::string bytes = io::read_file(shot);
  const io::Image page = io::decode_png(std::vector<std::uint8_t>(bytes.begin(), bytes.end()), shot);
  EXPECT_EQ(page.width, 900);
  EXPECT_EQ(page.height, 700);
  int coloured = 0;
  for (int y = 0; y < page.height; ++y)
    for (int x = 0; x < page.width; ++x) {
      const Eigen::Vector3i p = page.pixel(x, y);
      coloured += (p.maxCoeff() - p.minCoeff()) > 40 ? 1 : 0;  // saturated pixels: the colour bar and renders
    }
  EXPECT_GT(coloured, 1000);
}
