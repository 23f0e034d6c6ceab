#include "superpose/io/report.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/mesh/errors.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <set>
#include <sstream>

namespace superpose::io {

using nlohmann::json;

namespace {

json number(double x) { return std::isfinite(x) ? json(x) : json(nullptr); }

json stats_json(const ReportStats& s) {
  return {{"count", s.count}, {"mean_mm", number(s.mean_mm)}, {"rms_mm", number(s.rms_mm)}, {"p95_mm", number(s.p95_mm)},
          {"max_mm", number(s.max_mm)}};
}

std::string fixed(double x, int digits = 3) {
  if (!std::isfinite(x)) return "";
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", digits, x);
  return b;
}

// A share as "12.3 %" followed by `what`; "&ndash;" without data (HTML).
std::string percent(double share, const char* what = "") {
  return std::isfinite(share) ? fixed(100 * share, 1) + " %" + what : std::string("&ndash;");
}

std::string activations_text(const Activations& a, const char* sep) {
  std::string o;
  char b[32];
  for (const auto& [k, w] : a) {
    std::snprintf(b, sizeof b, "%g", w);
    o += (o.empty() ? "" : sep) + k + "=" + b;
  }
  return o;
}

std::string join(const std::vector<std::string>& v, const char* sep) {
  std::string o;
  for (const auto& s : v) o += (o.empty() ? "" : sep) + s;
  return o;
}

// The region names in order of first appearance.
std::vector<std::string> region_names(const Report& r) {
  std::vector<std::string> names;
  for (const auto& c : r.captures)
    for (const auto& g : c.regions)
      if (std::find(names.begin(), names.end(), g.region) == names.end()) names.push_back(g.region);
  return names;
}

}  // namespace

std::string html_escape(const std::string& s) {
  std::string o;
  o.reserve(s.size());
  for (char c : s) {
    switch (c) {
      case '&': o += "&amp;"; break;
      case '<': o += "&lt;"; break;
      case '>': o += "&gt;"; break;
      case '"': o += "&quot;"; break;
      case '\'': o += "&#39;"; break;
      default: o += c;
    }
  }
  return o;
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string o = "\"";
  for (char c : s) {
    if (c == '"') o += "\"\"";
    else if (c == '\n' || c == '\r') o += ' ';
    else o += c;
  }
  return o + "\"";
}


std::string base64_encode(const std::vector<std::uint8_t>& in) {
  static const char* tab = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  out.reserve((in.size() + 2) / 3 * 4);
  size_t i = 0;
  for (; i + 2 < in.size(); i += 3) {
    const unsigned v = (static_cast<unsigned>(in[i]) << 16) | (static_cast<unsigned>(in[i + 1]) << 8) | in[i + 2];
    out += tab[(v >> 18) & 63];
    out += tab[(v >> 12) & 63];
    out += tab[(v >> 6) & 63];
    out += tab[v & 63];
  }
  if (i + 1 == in.size()) {
    const unsigned v = static_cast<unsigned>(in[i]) << 16;
    out += tab[(v >> 18) & 63];
    out += tab[(v >> 12) & 63];
    out += "==";
  } else if (i + 2 == in.size()) {
    const unsigned v = (static_cast<unsigned>(in[i]) << 16) | (static_cast<unsigned>(in[i + 1]) << 8);
    out += tab[(v >> 18) & 63];
    out += tab[(v >> 12) & 63];
    out += tab[(v >> 6) & 63];
    out += '=';
  }
  return out;
}

std::vector<int> worst_first(const Report& r) {
  std::vector<int> order(r.captures.size());
  std::iota(order.begin(), order.end(), 0);
  auto key = [&](int i) {
    const auto& s = r.captures[static_cast<size_t>(i)].rig_to_scan;
    return s.count > 0 && std::isfinite(s.rms_mm) ? s.rms_mm : std::numeric_limits<double>::infinity();
  };
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    const double ka = key(a), kb = key(b);
    if (ka != kb) return ka > kb;
    return r.captures[static_cast<size_t>(a)].name < r.captures[static_cast<size_t>(b)].name;
  });
  return order;
}

json report_to_json(const Report& r) {
  json j;
  j["schema"] = kReportSchema;
  j["title"] = r.title;
  j["session"] = r.session;
  j["rig"] = r.rig;
  j["rule"] = r.rule;
  j["colour_scale"] = {{"min_mm", 0.0}, {"max_mm", r.colour_max_mm}, {"map", r.colour_map}};
  j["miss_mm"] = r.miss_mm;
  j["summary"] = r.summary;
  j["options"] = r.options;
  j["versions"] = r.versions;
  j["interference_suggestions"] = r.interference_suggestions;
  j["notes"] = r.notes;
  json caps = json::array();
  for (const auto& c : r.captures) {
    json cj;
    cj["name"] = c.name;
    cj["activations"] = c.activations;
    cj["correctives_active"] = c.correctives_active;
    cj["rig_to_scan"] = stats_json(c.rig_to_scan);
    cj["scan_to_rig"] = stats_json(c.scan_to_rig);
    cj["rig_to_scan_pure"] = stats_json(c.rig_to_scan_pure);
    cj["scan_to_rig_pure"] = stats_json(c.scan_to_rig_pure);
    cj["coverage"] = number(c.coverage);
    cj["coverage_pure"] = number(c.coverage_pure);
    cj["scan_missed"] = number(c.scan_missed);
    cj["scan_missed_pure"] = number(c.scan_missed_pure);
    json regions = json::object();
    for (const auto& g : c.regions)
      regions[g.region] = {{"rig_to_scan", stats_json(g.rig_to_scan)},
                           {"rig_to_scan_pure", stats_json(g.rig_to_scan_pure)},
                           {"coverage", number(g.coverage)}};
    cj["regions"] = regions;
    cj["alignment"] = {{"rms_mm", number(c.alignment.rms_mm)},
                       {"inlier_fraction", number(c.alignment.inlier_fraction)},
                       {"marker_shift_mm", number(c.alignment.marker_shift_mm)},
                       {"uncertainty_mm", number(c.alignment.uncertainty_mm)},
                       {"iterations", c.alignment.iterations},
                       {"stop", c.alignment.stop},
                       {"flags", c.alignment.flags}};
    cj["holdout"] = c.holdout ? stats_json(*c.holdout) : json(nullptr);
    cj["threshold_violations"] = c.threshold_violations;
    json imgs = json::array();
    for (const auto& im : c.images) imgs.push_back({{"caption", im.caption}, {"width", im.width}, {"height", im.height}});
    cj["images"] = imgs;
    caps.push_back(cj);
  }
  j["captures"] = caps;
  return j;
}

std::string report_to_csv(const Report& r) {
  const auto regions = region_names(r);
  std::ostringstream o;
  o << "capture,n_active,activations,rig_to_scan_rms_mm,rig_to_scan_p95_mm,rig_to_scan_max_mm,scan_to_rig_rms_mm,"
       "scan_to_rig_p95_mm,scan_to_rig_max_mm,pure_rig_to_scan_rms_mm,pure_rig_to_scan_p95_mm,pure_rig_to_scan_max_mm,"
       "pure_scan_to_rig_rms_mm,coverage,coverage_pure,scan_missed,scan_missed_pure,holdout_rms_mm,align_rms_mm,"
       "align_inlier_fraction,align_flags,threshold_violations";
  for (const auto& g : regions) o << "," << g << "_rms_mm";
  o << "\n";
  for (const auto& c : r.captures) {
    o << csv_field(c.name) << "," << c.activations.size() << "," << csv_field(activations_text(c.activations, ";")) << ","
      << fixed(c.rig_to_scan.rms_mm, 4) << "," << fixed(c.rig_to_scan.p95_mm, 4) << "," << fixed(c.rig_to_scan.max_mm, 4)
      << "," << fixed(c.scan_to_rig.rms_mm, 4) << "," << fixed(c.scan_to_rig.p95_mm, 4) << ","
      << fixed(c.scan_to_rig.max_mm, 4) << "," << fixed(c.rig_to_scan_pure.rms_mm, 4) << ","
      << fixed(c.rig_to_scan_pure.p95_mm, 4) << "," << fixed(c.rig_to_scan_pure.max_mm, 4) << ","
      << fixed(c.scan_to_rig_pure.rms_mm, 4) << "," << fixed(c.coverage, 4) << "," << fixed(c.coverage_pure, 4) << ","
      << fixed(c.scan_missed, 4) << "," << fixed(c.scan_missed_pure, 4) << ","
      << (c.holdout ? fixed(c.holdout->rms_mm, 4) : std::string()) << "," << fixed(c.alignment.rms_mm, 4) << ","
      << fixed(c.alignment.inlier_fraction, 4) << "," << csv_field(join(c.alignment.flags, "; ")) << ","
      << csv_field(join(c.threshold_violations, "; "));
    for (const auto& name : regions) {
      std::string v;
      for (const auto& g : c.regions)
        if (g.region == name) v = fixed(g.rig_to_scan.rms_mm, 4);
      o << "," << v;
    }
    o << "\n";
  }
  return o.str();
}

std::string report_to_html(const Report& r) {
  std::ostringstream h;
  auto img = [&](const ReportImage& im) {
    h << "<figure><img src=\"data:image/png;base64," << base64_encode(im.png) << "\" width=\"" << im.width
      << "\" height=\"" << im.height << "\" alt=\"" << html_escape(im.caption) << "\"><figcaption>"
      << html_escape(im.caption) << "</figcaption></figure>";
  };
  auto cell = [&](const ReportStats& s) {
    if (s.count == 0) return std::string("<td colspan=3 class=nodata>no data</td>");
    return "<td>" + fixed(s.rms_mm) + "</td><td>" + fixed(s.p95_mm) + "</td><td>" + fixed(s.max_mm) + "</td>";
  };
  h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>" << html_escape(r.title)
    << "</title>\n<style>\n"
       "body{font-family:sans-serif;margin:1.5em;color:#222}h1{font-size:1.4em}h2{font-size:1.15em;margin-top:1.6em}"
       "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right;font-size:0.9em}"
       "th{background:#f2f2f2}td.name{text-align:left;font-weight:bold}.bad{background:#fdd}.nodata{color:#999}"
       "figure{display:inline-block;margin:0 6px 0 0;vertical-align:top}figcaption{font-size:0.8em;text-align:center}"
       ".capture{border-top:2px solid #888;padding:0.6em 0}.flags{color:#a00}pre{background:#f7f7f7;padding:0.6em;"
       "font-size:0.8em;overflow:auto}\n</style></head><body>\n";
  h << "<h1>" << html_escape(r.title) << "</h1>\n<p>session <code>" << html_escape(r.session) << "</code>, rig <code>"
    << html_escape(r.rig) << "</code>, rule <code>" << html_escape(r.rule) << "</code>; distances in mm in the neutral"
    << " scan's frame. rig&rarr;scan: each face vertex of the rig to the aligned scan (no data over scan holes and"
    << " borders); scan&rarr;rig: scan points over the rig's face. Pure sum: correctives switched off.</p>\n";
  h << "<h2>Summary</h2>\n<pre>" << html_escape(r.summary.dump(1)) << "</pre>\n";
  if (r.unseen) {
    h << "<p>Skin that no capture's scan covers: there every shape is the fit's fill, and no residual below speaks"
         " for it.</p>";
    img(*r.unseen);
    h << "\n";
  }
  if (r.colour_bar) {
    h << "<p>Colour scale of the renders (rig&rarr;scan distance; grey: no data):</p>";
    img(*r.colour_bar);
    h << "\n";
  }
  // Table, worst first.
  const auto order = worst_first(r);
  h << "<h2>Captures, worst first</h2>\n<table><tr><th rowspan=2>capture</th><th colspan=3>rig&rarr;scan</th>"
       "<th colspan=3>scan&rarr;rig</th><th colspan=3>rig&rarr;scan, pure sum</th><th rowspan=2>coverage</th>"
       "<th rowspan=2>scan missed by "
    << html_escape(fixed(r.miss_mm, 1))
    << " mm</th><th rowspan=2>holdout rms</th><th rowspan=2>align rms</th><th rowspan=2>inliers</th></tr>\n<tr>";
  for (int k = 0; k < 3; ++k) h << "<th>rms</th><th>p95</th><th>max</th>";
  h << "</tr>\n";
  for (int i : order) {
    const auto& c = r.captures[static_cast<size_t>(i)];
    h << "<tr" << (c.threshold_violations.empty() ? "" : " class=bad") << "><td class=name><a href=\"#c" << i << "\">"
      << html_escape(c.name) << "</a></td>" << cell(c.rig_to_scan) << cell(c.scan_to_rig) << cell(c.rig_to_scan_pure)
      << "<td>" << fixed(100 * c.coverage, 1) << " %</td><td>" << percent(c.scan_missed) << "</td><td>"
      << (c.holdout ? fixed(c.holdout->rms_mm) : "") << "</td><td>"
      << fixed(c.alignment.rms_mm) << "</td><td>" << fixed(100 * c.alignment.inlier_fraction, 0) << " %</td></tr>\n";
  }
  h << "</table>\n";
  h << "<h2>Interference suggestions</h2>\n";
  if (r.interference_suggestions.empty()) h << "<p class=nodata>none</p>\n";
  else {
    h << "<ul>";
    for (const auto& s : r.interference_suggestions) h << "<li>" << html_escape(s) << "</li>";
    h << "</ul>\n";
  }
  if (!r.notes.empty()) {
    h << "<h2>Notes</h2><ul>";
    for (const auto& s : r.notes) h << "<li>" << html_escape(s) << "</li>";
    h << "</ul>\n";
  }
  h << "<h2>Per capture</h2>\n";
  for (int i : order) {
    const auto& c = r.captures[static_cast<size_t>(i)];
    h << "<div class=capture id=\"c" << i << "\"><h3>" << html_escape(c.name) << "</h3><p>"
      << html_escape(activations_text(c.activations, ", ")) << (c.correctives_active ? "" : " (no corrective active)")
      << "</p>\n";
    if (!c.threshold_violations.empty())
      h << "<p class=flags>over the limits: " << html_escape(join(c.threshold_violations, "; ")) << "</p>\n";
    h << "<table><tr><th></th><th>rms</th><th>p95</th><th>max</th><th>coverage / scan missed by "
      << html_escape(fixed(r.miss_mm, 1)) << " mm</th></tr>"
      << "<tr><td class=name>corrected rig&rarr;scan</td>" << cell(c.rig_to_scan) << "<td>" << fixed(100 * c.coverage, 1)
      << " %</td></tr><tr><td class=name>pure sum rig&rarr;scan</td>" << cell(c.rig_to_scan_pure) << "<td>"
      << fixed(100 * c.coverage_pure, 1) << " %</td></tr><tr><td class=name>corrected scan&rarr;rig</td>"
      << cell(c.scan_to_rig) << "<td>" << percent(c.scan_missed, " missed")
      << "</td></tr><tr><td class=name>pure sum scan&rarr;rig</td>"
      << cell(c.scan_to_rig_pure) << "<td>" << percent(c.scan_missed_pure, " missed") << "</td></tr>";
    if (c.holdout) h << "<tr><td class=name>holdout rig&rarr;scan</td>" << cell(*c.holdout) << "<td></td></tr>";
    for (const auto& g : c.regions)
      h << "<tr><td class=name>" << html_escape(g.region) << "</td>" << cell(g.rig_to_scan) << "<td>"
        << fixed(100 * g.coverage, 1) << " %</td></tr>";
    h << "</table>\n<p>alignment: rms " << fixed(c.alignment.rms_mm) << " mm, inliers "
      << fixed(100 * c.alignment.inlier_fraction, 0) << " %, marker shift " << fixed(c.alignment.marker_shift_mm)
      << " mm, uncertainty " << fixed(c.alignment.uncertainty_mm) << " mm, " << c.alignment.iterations << " iterations ("
      << html_escape(c.alignment.stop) << ")";
    if (!c.alignment.flags.empty()) h << " <span class=flags>" << html_escape(join(c.alignment.flags, "; ")) << "</span>";
    h << "</p>\n<div>";
    for (const auto& im : c.images) img(im);
    h << "</div></div>\n";
  }
  h << "<h2>Options</h2>\n<pre>" << html_escape(r.options.dump(1)) << "</pre>\n<h2>Versions</h2>\n<pre>"
    << html_escape(r.versions.dump(1)) << "</pre>\n</body></html>\n";
  return h.str();
}

void write_report(const std::string& folder, const Report& report) {
  write_text_atomic(folder + "/report.json", report_to_json(report).dump(1) + "\n");
  write_text_atomic(folder + "/report.csv", report_to_csv(report));
  write_text_atomic(folder + "/report.html", report_to_html(report));
}

}  // namespace superpose::io
