// Offscreen rendering of meshes for the validation report: a small z-buffer rasteriser (no GPU,
// no window) with smooth Lambert + ambient shading from vertex normals, per-vertex colours
// interpolated across triangles, a perceptual colour map for distances, a colour bar with mm ticks,
// and PNG encoding through OpenCV.
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

namespace superpose::io {

// An 8-bit RGB image, row-major, 3 bytes a pixel, top row first.
struct Image {
  int width = 0;
  int height = 0;
  std::vector<std::uint8_t> rgb;  // width * height * 3

  Image() = default;
  Image(int w, int h, const Eigen::Vector3d& fill = Eigen::Vector3d::Ones());
  Eigen::Vector3i pixel(int x, int y) const;  // 0..255 per channel
  void set(int x, int y, const Eigen::Vector3d& colour);  // colour in [0, 1]
};

// A camera looking from `eye` at `target`; `up` need not be orthogonal to the view direction.
//   orthographic: `height` is the world height (mm) seen by the image
//   perspective:  `fov_deg` is the vertical field of view
struct Camera {
  enum class Projection { orthographic, perspective };
  Projection projection = Projection::orthographic;
  Eigen::Vector3d eye = Eigen::Vector3d(0, 0, 1);
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  Eigen::Vector3d up = Eigen::Vector3d::UnitY();
  double height = 2.0;
  double fov_deg = 30.0;
  double near = 1e-3;  // perspective: points closer than this to the eye are clipped
};

// A camera that frames the points V seen from direction `view` (pointing from the object towards
// the camera) with `up` upwards, leaving `margin` (share of the image) free around them.
Camera frame_points(const RowMatrix3d& V, const Eigen::Vector3d& view, const Eigen::Vector3d& up,
                    Camera::Projection projection = Camera::Projection::orthographic, double aspect = 1.0,
                    double margin = 0.05);

struct RenderOptions {
  int width = 320;
  int height = 400;
  Eigen::Vector3d background = Eigen::Vector3d(1, 1, 1);
  Eigen::Vector3d base_colour = Eigen::Vector3d(0.72, 0.72, 0.72);  // when no vertex colours are given
  double ambient = 0.3;                         // shade = ambient + (1 - ambient) * max(0, n . l)
  Eigen::Vector3d light = Eigen::Vector3d(0.3, 0.4, 1.0);  // direction towards the light, camera frame
  bool two_sided = true;                        // light back faces with the flipped normal
};

// Renders the triangle mesh (V #V by 3, F #F by 3) with vertex normals N (#V by 3; empty: computed)
// and vertex colours C (#V by 3 in [0, 1]; empty: options.base_colour). Nearest surface wins per
// pixel (z-buffer); pixel centres inside a triangle (top-left rule not needed at this size: shared
// edges may be drawn twice, never left open). Throws InvalidInputError for mismatched sizes or an
// image size outside [1, 8192].
Image render_mesh(const RowMatrix3d& V, const RowMatrix3i& F, const RowMatrix3d& N, const RowMatrix3d& C,
                  const Camera& camera, const RenderOptions& options = {});

enum class ColourMap { viridis, turbo };

struct ColourScale {
  double min = 0.0;   // value mapped to the start of the map
  double max = 1.0;   // value mapped to the end (values beyond are clamped)
  ColourMap map = ColourMap::viridis;
  Eigen::Vector3d no_data = Eigen::Vector3d(0.85, 0.85, 0.85);  // NaN values
};

// The colour map at t in [0, 1] (clamped), through OpenCV's applyColorMap tables, RGB in [0, 1].
Eigen::Vector3d colour_at(double t, ColourMap map);
// #values by 3 colours.
RowMatrix3d colour_values(const std::vector<double>& values, const ColourScale& scale);

// A vertical colour bar of the scale with tick labels in mm (cv::putText), max at the top.
// `ticks` labelled values are evenly spaced between min and max.
Image colour_bar(const ColourScale& scale, int height, int ticks = 5, const std::string& unit = "mm");

// Places images left to right on one canvas (tops aligned, `gap` pixels of background between).
Image hconcat(const std::vector<Image>& images, int gap = 4, const Eigen::Vector3d& background = Eigen::Vector3d::Ones());

// PNG bytes of an image; InvalidInputError for an empty image, IoError when encoding fails.
std::vector<std::uint8_t> encode_png(const Image& image);
// Decodes PNG (or any format OpenCV reads) bytes to RGB; IoError naming `what` when they do not decode.
Image decode_png(const std::vector<std::uint8_t>& bytes, const std::string& what = "image");

// The OpenCV version the renderer was built with ("4.6.0"), for the report's provenance.
std::string opencv_version();

}  // namespace superpose::io
