// superpose view RIG_DIR [--session SESSION] [--port N] [--out DIR]
//
// Builds the viewer folder (the page assets installed next to the binary, rig.glb from the glTF
// exporter, rig.json, viewer.json naming the capture presets and any per-capture scan overlay or
// residual file) and either writes it to --out DIR or serves it on 127.0.0.1:PORT until Ctrl-C with
// a small GET-only HTTP server (docs/viewer.md).
#include "commands.hpp"
#include "validate_report.hpp"

#include "superpose/io/atomic_file.hpp"
#include "superpose/io/export_common.hpp"
#include "superpose/io/export_gltf.hpp"
#include "superpose/io/json_util.hpp"
#include "superpose/io/mesh_io.hpp"
#include "superpose/io/rig_io.hpp"
#include "superpose/io/session_io.hpp"
#include "superpose/mesh/closest_point.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/mesh/rigid.hpp"
#include "superpose/solver/validate.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <fcntl.h>
#include <poll.h>
#include <sys/sendfile.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cctype>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <cerrno>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <optional>
#include <sstream>

using nlohmann::json;
namespace fs = std::filesystem;

namespace superpose::app {
namespace {

constexpr int kDefaultPort = 8173;
const char* const kAssets[] = {"index.html", "viewer.css", "viewer.js"};

// The built page: $SUPERPOSE_VIEWER_DIR, else <dir of the executable>/viewer (CMake copies
// apps/viewer/dist there), else apps/viewer/dist of the source tree the binary was built from.
std::string viewer_assets_dir() {
  std::vector<std::string> tried;
  auto ok = [](const fs::path& d) { return fs::is_regular_file(d / "index.html") && fs::is_regular_file(d / "viewer.js"); };
  if (const char* env = std::getenv("SUPERPOSE_VIEWER_DIR")) {
    if (ok(env)) return env;
    tried.push_back(std::string(env) + " ($SUPERPOSE_VIEWER_DIR)");
  }
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    const fs::path d = exe.parent_path() / "viewer";
    if (ok(d)) return d.string();
    tried.push_back(d.string());
  }
#ifdef SUPERPOSE_VIEWER_SOURCE_DIST
  if (ok(SUPERPOSE_VIEWER_SOURCE_DIST)) return SUPERPOSE_VIEWER_SOURCE_DIST;
  tried.push_back(SUPERPOSE_VIEWER_SOURCE_DIST);
#endif
  std::string list;
  for (const auto& t : tried) list += (list.empty() ? "" : ", ") + t;
  throw IoError("viewer assets (index.html, viewer.js) not found in " + list +
                ": build the page with scripts/setup.sh (npm ci && npm run build in apps/viewer), then re-run cmake/ninja "
                "so they are copied next to the superpose binary, or set SUPERPOSE_VIEWER_DIR");
}

void copy_file(const std::string& from, const std::string& to) {
  std::ifstream in(from, std::ios::binary);
  if (!in) throw IoError(from + ": cannot be read");
  io::write_file_atomic(to, [&](std::ostream& out) { out << in.rdbuf(); });
}

// What `view --session` measures the captures with: the session's data and RIG_DIR/alignment.json
// (fit writes it: its refined fit_pose, else scan_to_neutral). Without the alignment (or when it
// does not cover this session's captures: a warning) there are no poses and no validation.
struct SessionMeasure {
  std::optional<io::SessionData> data;               // the scans as read once (none: read per capture)
  std::vector<std::optional<RigidTransform>> pose;   // per session capture
  std::optional<solver::ValidationResult> validation;
};

SessionMeasure measure_session(const std::string& rig_dir, const Session& s, const Rig& rig, const Console& con) {
  SessionMeasure m;
  m.pose.resize(s.scans.size());
  const std::string path = rig_dir + "/alignment.json";
  if (!fs::is_regular_file(path)) {
    con.progress("[view] " + path + " not found: the scan overlay needs it (or " + rig_dir +
                 "/aligned/ from fit --write-aligned), and so do the validation's residuals");
    return m;
  }
  std::vector<Scan> names(s.scans.size());
  for (size_t i = 0; i < s.scans.size(); ++i) names[i].name = s.scans[i].name;
  std::vector<solver::AlignmentResult> alignment;
  try {
    alignment = read_alignment(path, names);
  } catch (const InvalidInputError& e) {
    con.warn(std::string("[view] no scan overlay from the alignment: ") + e.what());
    return m;
  }
  for (size_t i = 0; i < alignment.size(); ++i) m.pose[i] = alignment[i].scan_to_neutral;
  // The residuals are the validation's own (solver::validate with its default options, on these
  // poses, as fit makes its report): the heatmap shows the distances report.json summarises.
  const std::string why = "[view] residuals computed here, not the validation's: ";
  try {
    io::LoadOptions lo;
    lo.warn = [&](const std::string& w) { con.warn("[view] " + w); };
    m.data = io::load_session(s, lo);
    if (rig.neutral.num_vertices() != m.data->template_mesh.num_vertices()) {
      con.warn(why + rig_dir + " has " + std::to_string(rig.neutral.num_vertices()) + " vertices, the session's template " +
               std::to_string(m.data->template_mesh.num_vertices()));
      return m;
    }
    solver::ValidateOptions vo;
    vo.scan_to_rig = false;  // the heatmap is on the rig: rig->scan only
    m.validation = solver::validate(rig, m.data->scans, m.data->neutral, m.data->template_markers, vo, alignment);
  } catch (const InvalidInputError& e) {
    con.warn(why + e.what());
  } catch (const IoError& e) {
    con.warn(why + e.what());
  }
  return m;
}

// The validation's rig->scan distances of one capture as the page's residual file: -1 where it has
// no data (outside the face, on a scan border, beyond max_distance_mm, normals apart); the colour
// scale ends at the capture's rig->scan p95, the figure report.json gives for it.
void write_validation_residual(const std::string& path, const solver::CaptureValidation& c) {
  json d = json::array();
  double largest = 0;
  for (double v : c.rig_to_scan_distance) {
    d.push_back(std::isfinite(v) ? v : -1.0);
    if (std::isfinite(v)) largest = std::max(largest, v);
  }
  const double top = c.rig_to_scan.p95_mm > 0 && std::isfinite(c.rig_to_scan.p95_mm) ? c.rig_to_scan.p95_mm : std::max(largest, 1e-6);
  io::write_json(path, json{{"distances_mm", d},
                            {"max_mm", top},
                            {"rms_mm", c.rig_to_scan.rms_mm},
                            {"p95_mm", c.rig_to_scan.p95_mm},
                            {"count", c.rig_to_scan.count},
                            {"source", "superpose view: the validation's rig->scan distances (solver::validate, default options, "
                                       "the rig folder's alignment.json; -1: no data); colour scale to the capture's p95"}});
}

// The distance of every rig vertex, evaluated at the capture's activations, to the scan's surface
// (in the rig's frame), written as the page's residual file; -1 where the closest point is on the
// scan's border (no real correspondence); the colour scale ends at the 95th percentile.
void write_residual(const std::string& path, const Rig& rig, const Activations& w, const Mesh& scan,
                    const std::string& scan_name) {
  const MeshSurface surface(scan.V, scan.F);
  const RowMatrix3d x = evaluate(rig, w);
  const std::vector<SurfaceHit> hits = surface.closest_all(x);
  const double to_mm = io::metres_per_unit(rig.units) * 1000.0;
  json d = json::array();
  std::vector<double> valid;
  for (const auto& h : hits) {
    const double v = h.valid() && !surface.on_border(h) ? std::sqrt(h.squared_distance) * to_mm : -1.0;
    d.push_back(v);
    if (v >= 0) valid.push_back(v);
  }
  double p95 = 0;
  if (!valid.empty()) {
    const size_t k = (valid.size() - 1) * 95 / 100;
    std::nth_element(valid.begin(), valid.begin() + static_cast<std::ptrdiff_t>(k), valid.end());
    p95 = valid[k];
  }
  io::write_json(path, json{{"distances_mm", d}, {"max_mm", std::max(p95, 1e-6)},
                            {"source", "superpose view: rig at the capture's activations to " + scan_name +
                                           " (closest point; -1 on the scan's border); colour scale to the 95th percentile"}});
}

// Writes the viewer folder into `dir`. Returns the number of capture presets.
size_t write_viewer_folder(const std::string& dir, const std::string& rig_dir, const std::string& session_path,
                           const Console& con) {
  const std::string assets = viewer_assets_dir();
  for (const char* f : kAssets) copy_file(assets + "/" + f, dir + "/" + f);
  json rig_json;
  const Rig rig = io::read_rig(rig_dir, &rig_json);
  con.progress("[view] " + rig_dir + ": " + std::to_string(rig.shapes.size()) + " muscle actions, " +
               std::to_string(rig.correctives.size()) + " correctives, rule " + to_string(rig.rule));
  // The page computes the normals of the evaluated mesh itself: the targets' NORMAL deltas (half
  // the file) are left out of the viewer's copy (`superpose export --format glb` writes them).
  io::GltfExportOptions glb;
  glb.target_normals = false;
  io::write_gltf(dir + "/rig.glb", rig, glb);
  json extra = json::object();
  const json base = io::rig_to_json(rig);
  for (const auto& [k, v] : rig_json.items())
    if (!base.contains(k)) extra[k] = v;  // provenance, residuals of the fit
  io::write_json(dir + "/rig.json", io::rig_to_json(rig, extra));

  json captures = json::array();
  if (!session_path.empty()) {
    const Session s = io::read_session(session_path);
    for (const auto& sc : s.scans)
      for (const auto& [name, w] : sc.activations)
        if (rig.shape_index(name) < 0)
          throw InvalidInputError(session_path + ": capture '" + sc.name + "': activation '" + name +
                                  "' is not a muscle action of the rig in " + rig_dir);
    const SessionMeasure measure = measure_session(rig_dir, s, rig, con);
    io::make_directories(dir + "/captures");
    // One capture per task: its scan in the rig's frame and its residuals are independent files.
    std::vector<json> entries(s.scans.size());
    std::vector<std::string> sources(s.scans.size());
    parallel_for(static_cast<int>(s.scans.size()), 0, [&](int i) {
      check_interrupt();
      const size_t k = static_cast<size_t>(i);
      const ScanRef& sc = s.scans[k];
      json c{{"name", sc.name}, {"activations", json::object()}};
      for (const auto& [name, w] : sc.activations) c["activations"][name] = w;
      // The scan in the rig's frame: RIG_DIR/aligned/<capture>.ply (fit --write-aligned) as it is,
      // else the session's scan moved by the capture's pose from RIG_DIR/alignment.json.
      const std::string aligned = rig_dir + "/aligned/" + sc.name + ".ply";
      const std::string out_scan = dir + "/captures/" + sc.name + ".ply";
      const std::string residual = rig_dir + "/residuals/" + sc.name + ".json";
      const std::string out_residual = dir + "/captures/" + sc.name + ".residual.json";
      const bool validated = measure.validation.has_value() && !fs::is_regular_file(residual);
      std::optional<Mesh> scan;
      if (fs::is_regular_file(aligned)) {
        copy_file(aligned, out_scan);
        c["scan"] = "captures/" + sc.name + ".ply";
        if (!fs::is_regular_file(residual) && !validated) scan = io::read_mesh(aligned);  // read only for the residual
        sources[k] = "aligned";
      } else if (measure.pose[k] && (measure.data || fs::is_regular_file(sc.mesh_path))) {
        scan = measure.data ? measure.data->scans[k].mesh : io::read_mesh(sc.mesh_path);
        transform_mesh(*scan, *measure.pose[k]);
        io::WriteMeshOptions wo;
        wo.normals = false;  // the page computes its own
        io::write_ply(out_scan, *scan, wo);
        c["scan"] = "captures/" + sc.name + ".ply";
        sources[k] = "pose";
      }
      // Per-vertex residual distances ({"distances_mm": [...]} per rig vertex): the rig folder's
      // file, else the validation's, else (no alignment) computed from the aligned scan when it has faces.
      if (fs::is_regular_file(residual)) {
        copy_file(residual, out_residual);
        c["residual"] = "captures/" + sc.name + ".residual.json";
      } else if (validated) {
        write_validation_residual(out_residual, measure.validation->captures[k]);
        c["residual"] = "captures/" + sc.name + ".residual.json";
      } else if (scan && scan->F.rows() > 0) {
        write_residual(out_residual, rig, sc.activations, *scan,
                       sources[k] == "aligned" ? aligned : sc.mesh_path + " (posed by " + rig_dir + "/alignment.json)");
        c["residual"] = "captures/" + sc.name + ".residual.json";
      }
      entries[k] = std::move(c);
    });
    size_t from_aligned = 0, from_pose = 0, residuals = 0;
    for (size_t i = 0; i < entries.size(); ++i) {
      from_aligned += sources[i] == "aligned";
      from_pose += sources[i] == "pose";
      residuals += entries[i].contains("residual");
      captures.push_back(std::move(entries[i]));
    }
    con.progress("[view] " + std::to_string(captures.size()) + " capture presets, " + std::to_string(from_aligned + from_pose) +
                 " with a scan in the rig's frame (" + std::to_string(from_aligned) + " from " + rig_dir + "/aligned/, " +
                 std::to_string(from_pose) + " from the session's scans posed by " + rig_dir + "/alignment.json), " +
                 std::to_string(residuals) + " with residuals" +
                 (measure.validation ? " (the validation's rig->scan distances)" : ""));
  }
  io::write_json(dir + "/viewer.json", json{{"schema", "superpose.viewer/1"}, {"glb", "rig.glb"}, {"rig", "rig.json"},
                                            {"captures", captures}});
  return captures.size();
}

// --- the HTTP server ----------------------------------------------------------------------------

std::string content_type(const std::string& path) {
  static const std::pair<const char*, const char*> types[] = {
      {".html", "text/html; charset=utf-8"}, {".js", "text/javascript; charset=utf-8"},
      {".css", "text/css; charset=utf-8"},   {".json", "application/json"},
      {".glb", "model/gltf-binary"},         {".png", "image/png"},
      {".txt", "text/plain; charset=utf-8"}, {".ply", "application/octet-stream"}};
  for (const auto& [ext, type] : types) {
    const size_t n = std::strlen(ext);
    if (path.size() >= n && path.compare(path.size() - n, n, ext) == 0) return type;
  }
  return "application/octet-stream";
}

// Percent-decodes a URL path; false on a malformed escape or a NUL byte.
bool url_decode(const std::string& in, std::string* out) {
  out->clear();
  for (size_t i = 0; i < in.size(); ++i) {
    if (in[i] != '%') {
      out->push_back(in[i]);
      continue;
    }
    if (i + 2 >= in.size() || !std::isxdigit(static_cast<unsigned char>(in[i + 1])) ||
        !std::isxdigit(static_cast<unsigned char>(in[i + 2])))
      return false;
    const char c = static_cast<char>(std::stoi(in.substr(i + 1, 2), nullptr, 16));
    if (c == '\0') return false;
    out->push_back(c);
    i += 2;
  }
  return true;
}

// The file under `root` a request path names, or "" when it is not allowed (no "..", no "\",
// no hidden names, must start with "/").
std::string resolve(const std::string& root, const std::string& target) {
  std::string path = target.substr(0, target.find_first_of("?#"));
  std::string decoded;
  if (path.empty() || path[0] != '/' || !url_decode(path, &decoded)) return "";
  if (decoded.find('\\') != std::string::npos) return "";
  std::stringstream ss(decoded);
  std::string seg, rel;
  while (std::getline(ss, seg, '/')) {
    if (seg.empty()) continue;
    if (seg == "." || seg == ".." || seg[0] == '.') return "";
    rel += "/" + seg;
  }
  if (rel.empty()) rel = "/index.html";
  return root + rel;
}

void send_all(int fd, const std::string& data) {
  size_t sent = 0;
  while (sent < data.size()) {
    const ssize_t n = ::send(fd, data.data() + sent, data.size() - sent, MSG_NOSIGNAL);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return;  // the client went away
    sent += static_cast<size_t>(n);
  }
}

std::string response_head(int code, const std::string& reason, const std::string& type, size_t length) {
  std::string h = "HTTP/1.1 " + std::to_string(code) + " " + reason + "\r\nContent-Type: " + type +
                  "\r\nContent-Length: " + std::to_string(length) +
                  "\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\nConnection: close\r\n";
  if (code == 405) h += "Allow: GET\r\n";
  return h + "\r\n";
}

void respond(int fd, int code, const std::string& reason, const std::string& type, const std::string& body) {
  send_all(fd, response_head(code, reason, type, body.size()) + body);
}

// A file as the body: the head goes out at once and the file follows straight from the page cache
// (sendfile), so the first bytes of the 4-7 MB rig are on their way at once, not after the whole
// file was read into memory and copied twice (on the loaded 2-core machine the browser saw the
// rig's first byte 0.2-0.8 s after asking; now 2-15 ms).
void respond_file(int fd, const std::string& file) {
  const int in = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  struct stat st {};
  if (in < 0 || ::fstat(in, &st) != 0 || !S_ISREG(st.st_mode)) {
    if (in >= 0) ::close(in);
    return respond(fd, 404, "Not Found", "text/plain", "not found\n");
  }
  const size_t size = static_cast<size_t>(st.st_size);
  send_all(fd, response_head(200, "OK", content_type(file), size));
  off_t offset = 0;
  while (static_cast<size_t>(offset) < size) {
    const ssize_t n = ::sendfile(fd, in, &offset, size - static_cast<size_t>(offset));
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;  // the client went away, or the file shrank
  }
  ::close(in);
}

void handle(int fd, const std::string& root) {
  std::string req;
  char buf[4096];
  while (req.find("\r\n\r\n") == std::string::npos && req.size() < 16384) {
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 5000) <= 0) return;  // a client that sends nothing is dropped
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) return;
    req.append(buf, static_cast<size_t>(n));
  }
  const std::string line = req.substr(0, req.find("\r\n"));
  std::istringstream ls(line);
  std::string method, target, version;
  ls >> method >> target >> version;
  if (version.rfind("HTTP/1.", 0) != 0) return respond(fd, 400, "Bad Request", "text/plain", "bad request\n");
  if (method != "GET") return respond(fd, 405, "Method Not Allowed", "text/plain", "only GET\n");
  const std::string file = resolve(root, target);
  std::error_code ec;
  if (file.empty()) return respond(fd, 403, "Forbidden", "text/plain", "forbidden\n");
  if (!fs::is_regular_file(file, ec)) return respond(fd, 404, "Not Found", "text/plain", "not found\n");
  respond_file(fd, file);
}

// Serves `root` on 127.0.0.1:port until interrupt_flag() is set. Port 0 takes a free port.
void serve(const std::string& root, int port, const Console& con) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw IoError(std::string("view: socket(): ") + std::strerror(errno));
  const int one = 1;
  ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 || ::listen(fd, 16) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd);
    throw IoError("view: cannot listen on 127.0.0.1:" + std::to_string(port) + ": " + why +
                  " (another program on that port? choose one with --port N, 0 for any free port)");
  }
  socklen_t len = sizeof addr;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  std::cout << "serving http://127.0.0.1:" << ntohs(addr.sin_port) << "/ (Ctrl-C to stop)" << std::endl;
  con.progress("[view] serving " + root);
  // One thread per connection: a browser opens several at once (and some it never sends on, which
  // handle() drops after 5 s), so serving them one after the other held the page's script behind
  // an idle socket or the 7 MB rig. A client that stops reading is dropped after 10 s.
  std::atomic<int> active{0};
  std::mutex mu;
  std::condition_variable done;
  while (!interrupt_flag().load()) {
    if (active.load() >= 32) {  // enough for a browser; later connections wait in the listen queue
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      continue;
    }
    pollfd p{fd, POLLIN, 0};
    if (::poll(&p, 1, 250) <= 0) continue;
    const int c = ::accept(fd, nullptr, nullptr);
    if (c < 0) continue;
    timeval tv{10, 0};
    ::setsockopt(c, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
    ++active;
    std::thread([c, &root, &active, &mu, &done] {
      handle(c, root);
      ::close(c);
      std::lock_guard<std::mutex> lock(mu);
      --active;
      done.notify_all();
    }).detach();
  }
  ::close(fd);
  std::unique_lock<std::mutex> lock(mu);
  done.wait(lock, [&] { return active.load() == 0; });  // each ends within the 5 s / 10 s timeouts
}

}  // namespace

int cmd_view(int argc, char** argv, const Console& con) {
  const Args a = parse_args(argc, argv, {"session", "port", "out"}, {});
  if (a.positional.size() != 1) throw UsageError("view takes one RIG_DIR (a folder written by fit)");
  const int port = a.get_int("port", kDefaultPort);
  if (port < 0 || port > 65535) throw UsageError("--port: " + std::to_string(port) + " (expected 0..65535)");
  if (a.has("out") && a.has("port")) throw UsageError("view: --out DIR writes the folder and serves nothing; drop --port");
  const auto t0 = std::chrono::steady_clock::now();
  const std::string session = a.get("session");
  if (a.has("out")) {
    io::StagedDirectory staged(a.get("out"));
    const size_t n = write_viewer_folder(staged.path(), a.positional[0], session, con);
    staged.commit();
    char line[64];
    std::snprintf(line, sizeof line, "%.2f s", std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    con.progress("[view] wrote " + a.get("out") + " (" + std::to_string(n) + " capture presets) in " + line +
                 "; open index.html through any static HTTP server (browsers block fetch() from file://)");
    return kOk;
  }
  char tmpl[] = "/tmp/superpose-view-XXXXXX";
  if (!::mkdtemp(tmpl)) throw IoError(std::string("view: cannot create a folder in /tmp: ") + std::strerror(errno));
  const std::string dir = tmpl;
  struct Cleanup {
    std::string d;
    ~Cleanup() {
      std::error_code ec;
      fs::remove_all(d, ec);
    }
  } cleanup{dir};
  write_viewer_folder(dir, a.positional[0], session, con);
  serve(dir, port, con);
  con.progress("[view] stopped");
  return kOk;
}

}  // namespace superpose::app
