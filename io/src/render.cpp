#include "superpose/io/render.hpp"

#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace superpose::io {

namespace {

std::uint8_t to_byte(double x) {
  return static_cast<std::uint8_t>(std::lround(std::clamp(x, 0.0, 1.0) * 255.0));
}

void check_size(int w, int h, const char* what) {
  if (w < 1 || h < 1 || w > 8192 || h > 8192)
    throw InvalidInputError(std::string(what) + ": image size " + std::to_string(w) + "x" + std::to_string(h) +
                            " outside 1..8192");
}

// Orthonormal camera basis: right, up, back (towards the camera).
struct Basis {
  Eigen::Vector3d right, up, back;
};
Basis camera_basis(const Eigen::Vector3d& view, const Eigen::Vector3d& up) {
  Basis b;
  b.back = view.normalized();
  Eigen::Vector3d r = up.cross(b.back);
  if (r.norm() < 1e-9) r = b.back.unitOrthogonal();
  b.right = r.normalized();
  b.up = b.back.cross(b.right);
  return b;
}

cv::Mat to_mat(const Image& im) {
  cv::Mat m(im.height, im.width, CV_8UC3);
  for (int y = 0; y < im.height; ++y)
    for (int x = 0; x < im.width; ++x) {
      const size_t i = (static_cast<size_t>(y) * static_cast<size_t>(im.width) + static_cast<size_t>(x)) * 3;
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(im.rgb[i + 2], im.rgb[i + 1], im.rgb[i]);
    }
  return m;
}

Image from_mat(const cv::Mat& m) {
  Image im;
  im.width = m.cols;
  im.height = m.rows;
  im.rgb.resize(static_cast<size_t>(m.cols) * static_cast<size_t>(m.rows) * 3);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x) {
      const cv::Vec3b p = m.at<cv::Vec3b>(y, x);
      const size_t i = (static_cast<size_t>(y) * static_cast<size_t>(m.cols) + static_cast<size_t>(x)) * 3;
      im.rgb[i] = p[2];
      im.rgb[i + 1] = p[1];
      im.rgb[i + 2] = p[0];
    }
  return im;
}

// 256 RGB entries of an OpenCV colour map.
std::array<Eigen::Vector3d, 256> make_table(int cv_map) {
  cv::Mat ramp(256, 1, CV_8UC1);
  for (int i = 0; i < 256; ++i) ramp.at<std::uint8_t>(i, 0) = static_cast<std::uint8_t>(i);
  cv::Mat out;
  cv::applyColorMap(ramp, out, cv_map);
  std::array<Eigen::Vector3d, 256> t;
  for (int i = 0; i < 256; ++i) {
    const cv::Vec3b p = out.at<cv::Vec3b>(i, 0);
    t[static_cast<size_t>(i)] = Eigen::Vector3d(p[2], p[1], p[0]) / 255.0;
  }
  return t;
}

}  // namespace

Image::Image(int w, int h, const Eigen::Vector3d& fill) : width(w), height(h) {
  check_size(w, h, "Image");
  rgb.resize(static_cast<size_t>(w) * static_cast<size_t>(h) * 3);
  const std::uint8_t c[3] = {to_byte(fill.x()), to_byte(fill.y()), to_byte(fill.z())};
  for (size_t i = 0; i < rgb.size(); ++i) rgb[i] = c[i % 3];
}

Eigen::Vector3i Image::pixel(int x, int y) const {
  const size_t i = (static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x)) * 3;
  return Eigen::Vector3i(rgb[i], rgb[i + 1], rgb[i + 2]);
}

void Image::set(int x, int y, const Eigen::Vector3d& c) {
  const size_t i = (static_cast<size_t>(y) * static_cast<size_t>(width) + static_cast<size_t>(x)) * 3;
  rgb[i] = to_byte(c.x());
  rgb[i + 1] = to_byte(c.y());
  rgb[i + 2] = to_byte(c.z());
}

Camera frame_points(const RowMatrix3d& V, const Eigen::Vector3d& view, const Eigen::Vector3d& up,
                    Camera::Projection projection, double aspect, double margin) {
  if (V.rows() == 0) throw InvalidInputError("frame_points: no points to frame");
  const Basis b = camera_basis(view, up);
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity()), hi = -lo;
  for (Eigen::Index i = 0; i < V.rows(); ++i) {
    const Eigen::Vector3d p = V.row(i).transpose();
    const Eigen::Vector3d c(p.dot(b.right), p.dot(b.up), p.dot(b.back));
    lo = lo.cwiseMin(c);
    hi = hi.cwiseMax(c);
  }
  const Eigen::Vector3d mid = 0.5 * (lo + hi);
  Camera cam;
  cam.projection = projection;
  cam.up = b.up;
  cam.target = mid.x() * b.right + mid.y() * b.up + mid.z() * b.back;
  const double h = std::max({hi.y() - lo.y(), (hi.x() - lo.x()) / std::max(aspect, 1e-6), 1e-9}) / (1.0 - 2.0 * margin);
  const double depth = hi.z() - lo.z();
  cam.height = h;
  if (projection == Camera::Projection::orthographic) {
    cam.eye = cam.target + b.back * (depth + h);
  } else {
    const double dist = 0.5 * h / std::tan(0.5 * cam.fov_deg * M_PI / 180.0) + 0.5 * depth;
    cam.eye = cam.target + b.back * dist;
  }
  return cam;
}

Image render_mesh(const RowMatrix3d& V, const RowMatrix3i& F, const RowMatrix3d& N_in, const RowMatrix3d& C,
                  const Camera& camera, const RenderOptions& o) {
  check_size(o.width, o.height, "render_mesh");
  if (N_in.rows() != 0 && N_in.rows() != V.rows())
    throw InvalidInputError("render_mesh: " + std::to_string(N_in.rows()) + " normals for " + std::to_string(V.rows()) +
                            " vertices");
  if (C.rows() != 0 && C.rows() != V.rows())
    throw InvalidInputError("render_mesh: " + std::to_string(C.rows()) + " colours for " + std::to_string(V.rows()) +
                            " vertices");
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      if (F(f, k) < 0 || F(f, k) >= V.rows())
        throw InvalidInputError("render_mesh: face " + std::to_string(f) + " names vertex " + std::to_string(F(f, k)) +
                                " of " + std::to_string(V.rows()));
  const RowMatrix3d N = N_in.rows() ? N_in : vertex_normals(V, F);
  Image im(o.width, o.height, o.background);
  const Basis b = camera_basis(camera.eye - camera.target, camera.up);
  const int W = o.width, H = o.height;
  const double aspect = static_cast<double>(W) / H;
  const bool persp = camera.projection == Camera::Projection::perspective;
  const double half_h = 0.5 * camera.height;
  const double focal = 1.0 / std::tan(0.5 * camera.fov_deg * M_PI / 180.0);
  const Eigen::Vector3d light = o.light.normalized();

  // Project every vertex: screen x, y (pixels) and depth along the view (larger = farther).
  const Eigen::Index nv = V.rows();
  std::vector<Eigen::Vector3d> S(static_cast<size_t>(nv));
  std::vector<Eigen::Vector3d> Nc(static_cast<size_t>(nv));
  for (Eigen::Index i = 0; i < nv; ++i) {
    const Eigen::Vector3d d = V.row(i).transpose() - camera.eye;
    const double cx = d.dot(b.right), cy = d.dot(b.up), depth = -d.dot(b.back);
    double nx, ny;
    if (persp) {
      const double z = std::max(depth, 1e-12);
      nx = focal * cx / (z * aspect);
      ny = focal * cy / z;
    } else {
      nx = cx / (half_h * aspect);
      ny = cy / half_h;
    }
    S[static_cast<size_t>(i)] = Eigen::Vector3d((nx + 1.0) * 0.5 * W, (1.0 - ny) * 0.5 * H, depth);
    const Eigen::Vector3d n = N.row(i).transpose();
    Nc[static_cast<size_t>(i)] = Eigen::Vector3d(n.dot(b.right), n.dot(b.up), n.dot(b.back));
  }
  std::vector<double> zbuf(static_cast<size_t>(W) * static_cast<size_t>(H), std::numeric_limits<double>::infinity());
  const double near = persp ? camera.near : -std::numeric_limits<double>::infinity();
  for (Eigen::Index f = 0; f < F.rows(); ++f) {
    const int i0 = F(f, 0), i1 = F(f, 1), i2 = F(f, 2);
    const Eigen::Vector3d& a = S[static_cast<size_t>(i0)];
    const Eigen::Vector3d& bb = S[static_cast<size_t>(i1)];
    const Eigen::Vector3d& c = S[static_cast<size_t>(i2)];
    if (a.z() < near || bb.z() < near || c.z() < near) continue;
    const double area = (bb.x() - a.x()) * (c.y() - a.y()) - (bb.y() - a.y()) * (c.x() - a.x());
    if (std::abs(area) < 1e-12) continue;
    const int x0 = std::max(0, static_cast<int>(std::floor(std::min({a.x(), bb.x(), c.x()}))));
    const int x1 = std::min(W - 1, static_cast<int>(std::ceil(std::max({a.x(), bb.x(), c.x()}))));
    const int y0 = std::max(0, static_cast<int>(std::floor(std::min({a.y(), bb.y(), c.y()}))));
    const int y1 = std::min(H - 1, static_cast<int>(std::ceil(std::max({a.y(), bb.y(), c.y()}))));
    for (int y = y0; y <= y1; ++y) {
      const double py = y + 0.5;
      for (int x = x0; x <= x1; ++x) {
        const double px = x + 0.5;
        // Barycentric coordinates in screen space.
        double l0 = ((bb.x() - px) * (c.y() - py) - (bb.y() - py) * (c.x() - px)) / area;
        double l1 = ((c.x() - px) * (a.y() - py) - (c.y() - py) * (a.x() - px)) / area;
        double l2 = 1.0 - l0 - l1;
        constexpr double eps = -1e-9;
        if (l0 < eps || l1 < eps || l2 < eps) continue;
        double depth;
        if (persp) {  // perspective-correct weights
          const double w0 = l0 / a.z(), w1 = l1 / bb.z(), w2 = l2 / c.z();
          const double sw = w0 + w1 + w2;
          depth = 1.0 / sw;
          l0 = w0 / sw;
          l1 = w1 / sw;
          l2 = w2 / sw;
        } else {
          depth = l0 * a.z() + l1 * bb.z() + l2 * c.z();
        }
        const size_t zi = static_cast<size_t>(y) * static_cast<size_t>(W) + static_cast<size_t>(x);
        if (!(depth < zbuf[zi])) continue;
        zbuf[zi] = depth;
        Eigen::Vector3d n = l0 * Nc[static_cast<size_t>(i0)] + l1 * Nc[static_cast<size_t>(i1)] + l2 * Nc[static_cast<size_t>(i2)];
        const double len = n.norm();
        n = len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::UnitZ();
        if (o.two_sided && n.z() < 0) n = -n;
        const double shade = o.ambient + (1.0 - o.ambient) * std::max(0.0, n.dot(light));
        const Eigen::Vector3d base = C.rows() ? Eigen::Vector3d(l0 * C.row(i0).transpose() + l1 * C.row(i1).transpose() +
                                                                l2 * C.row(i2).transpose())
                                              : o.base_colour;
        im.set(x, y, base * shade);
      }
    }
  }
  return im;
}

Eigen::Vector3d colour_at(double t, ColourMap map) {
  static const std::array<Eigen::Vector3d, 256> viridis = make_table(cv::COLORMAP_VIRIDIS);
  static const std::array<Eigen::Vector3d, 256> turbo = make_table(cv::COLORMAP_TURBO);
  const auto& tab = map == ColourMap::viridis ? viridis : turbo;
  if (!std::isfinite(t)) t = 0.0;
  const double x = std::clamp(t, 0.0, 1.0) * 255.0;
  const int i = std::min(254, static_cast<int>(x));
  const double f = x - i;
  return (1.0 - f) * tab[static_cast<size_t>(i)] + f * tab[static_cast<size_t>(i) + 1];
}

RowMatrix3d colour_values(const std::vector<double>& values, const ColourScale& s) {
  RowMatrix3d C(static_cast<Eigen::Index>(values.size()), 3);
  const double span = s.max - s.min;
  for (size_t i = 0; i < values.size(); ++i) {
    const double v = values[i];
    const Eigen::Vector3d c = std::isfinite(v) ? colour_at(span > 0 ? (v - s.min) / span : 0.0, s.map) : s.no_data;
    C.row(static_cast<Eigen::Index>(i)) = c.transpose();
  }
  return C;
}

Image colour_bar(const ColourScale& s, int height, int ticks, const std::string& unit) {
  const int width = 96, bar_x0 = 8, bar_x1 = 30, top = 22, bottom = height - 12;
  check_size(width, height, "colour_bar");
  if (bottom - top < 10) throw InvalidInputError("colour_bar: height " + std::to_string(height) + " too small (>= 45)");
  Image im(width, height);
  for (int y = top; y <= bottom; ++y) {
    const double t = static_cast<double>(bottom - y) / (bottom - top);
    const Eigen::Vector3d c = colour_at(t, s.map);
    for (int x = bar_x0; x <= bar_x1; ++x) im.set(x, y, c);
  }
  cv::Mat m = to_mat(im);
  cv::rectangle(m, cv::Point(bar_x0 - 1, top - 1), cv::Point(bar_x1 + 1, bottom + 1), cv::Scalar(0, 0, 0), 1);
  cv::putText(m, unit, cv::Point(bar_x0, 14), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  const int nt = std::max(2, ticks);
  for (int k = 0; k < nt; ++k) {
    const double t = static_cast<double>(k) / (nt - 1);
    const double v = s.min + t * (s.max - s.min);
    const int y = bottom - static_cast<int>(std::lround(t * (bottom - top)));
    cv::line(m, cv::Point(bar_x1 + 1, y), cv::Point(bar_x1 + 5, y), cv::Scalar(0, 0, 0), 1);
    char label[32];
    std::snprintf(label, sizeof label, k == nt - 1 ? ">=%.3g" : "%.3g", v);
    cv::putText(m, label, cv::Point(bar_x1 + 8, y + 4), cv::FONT_HERSHEY_SIMPLEX, 0.38, cv::Scalar(0, 0, 0), 1,
                cv::LINE_AA);
  }
  return from_mat(m);
}

Image hconcat(const std::vector<Image>& images, int gap, const Eigen::Vector3d& background) {
  int w = 0, h = 0;
  for (const auto& im : images) {
    w += im.width;
    h = std::max(h, im.height);
  }
  if (images.empty() || w == 0) throw InvalidInputError("hconcat: no images");
  w += gap * static_cast<int>(images.size() - 1);
  Image out(w, h, background);
  int x0 = 0;
  for (const auto& im : images) {
    for (int y = 0; y < im.height; ++y)
      std::copy_n(im.rgb.begin() + static_cast<std::ptrdiff_t>(static_cast<size_t>(y) * static_cast<size_t>(im.width) * 3),
                  static_cast<size_t>(im.width) * 3,
                  out.rgb.begin() + static_cast<std::ptrdiff_t>((static_cast<size_t>(y) * static_cast<size_t>(w) +
                                                                 static_cast<size_t>(x0)) * 3));
    x0 += im.width + gap;
  }
  return out;
}

std::vector<std::uint8_t> encode_png(const Image& image) {
  if (image.width <= 0 || image.height <= 0 ||
      image.rgb.size() != static_cast<size_t>(image.width) * static_cast<size_t>(image.height) * 3)
    throw InvalidInputError("encode_png: empty or inconsistent image (" + std::to_string(image.width) + "x" +
                            std::to_string(image.height) + ", " + std::to_string(image.rgb.size()) + " bytes)");
  std::vector<std::uint8_t> out;
  if (!cv::imencode(".png", to_mat(image), out)) throw IoError("encode_png: OpenCV could not encode the image");
  return out;
}

Image decode_png(const std::vector<std::uint8_t>& bytes, const std::string& what) {
  if (bytes.empty()) throw IoError(what + ": no image data");
  cv::Mat m;
  try {
    m = cv::imdecode(bytes, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    throw IoError(what + ": does not decode as an image (" + e.what() + ")");
  }
  if (m.empty()) throw IoError(what + ": does not decode as an image");
  return from_mat(m);
}

std::string opencv_version() { return CV_VERSION; }

}  // namespace superpose::io
