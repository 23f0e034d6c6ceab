// The offscreen rasteriser: depth order, colour mapping, sizes, PNG round trip, on synthetic scenes.
#include "superpose/io/render.hpp"
#include "superpose/mesh/errors.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

using namespace superpose;

namespace {

// One triangle in the plane z = depth covering the centre of a 2x2 view, with a flat colour.
void add_triangle(RowMatrix3d& V, RowMatrix3i& F, RowMatrix3d& C, double z, const Eigen::Vector3d& colour) {
  const Eigen::Index b = V.rows();
  V.conservativeResize(b + 3, 3);
  C.conservativeResize(b + 3, 3);
  F.conservativeResize(F.rows() + 1, 3);
  V.row(b) << -0.9, -0.9, z;
  V.row(b + 1) << 0.9, -0.9, z;
  V.row(b + 2) << 0.0, 0.9, z;
  for (int k = 0; k < 3; ++k) C.row(b + k) = colour.transpose();
  F.row(F.rows() - 1) << static_cast<int>(b), static_cast<int>(b + 1), static_cast<int>(b + 2);
}

io::Camera front_camera(io::Camera::Projection p) {
  io::Camera cam;
  cam.projection = p;
  cam.eye = Eigen::Vector3d(0, 0, 5);  // looking down -z: larger z is nearer
  cam.target = Eigen::Vector3d::Zero();
  cam.up = Eigen::Vector3d::UnitY();
  cam.height = 2.0;
  cam.fov_deg = 30.0;
  return cam;
}

io::RenderOptions flat_options(int w, int h) {
  io::RenderOptions o;
  o.width = w;
  o.height = h;
  o.ambient = 1.0;  // unshaded: the pixel is the vertex colour
  o.background = Eigen::Vector3d(1, 1, 1);
  return o;
}

}  // namespace

TEST(Render, NearTriangleOccludesFarOneWhateverTheDrawingOrder) {
  for (auto proj : {io::Camera::Projection::orthographic, io::Camera::Projection::perspective}) {
    for (bool near_first : {true, false}) {
      RowMatrix3d V(0, 3), C(0, 3);
      RowMatrix3i F(0, 3);
      const Eigen::Vector3d red(1, 0, 0), blue(0, 0, 1);
      if (near_first) {
        add_triangle(V, F, C, 1.0, red);
        add_triangle(V, F, C, -1.0, blue);
      } else {
        add_triangle(V, F, C, -1.0, blue);
        add_triangle(V, F, C, 1.0, red);
      }
      const io::Image im = io::render_mesh(V, F, RowMatrix3d(), C, front_camera(proj), flat_options(64, 48));
      ASSERT_EQ(im.width, 64);
      ASSERT_EQ(im.height, 48);
      const Eigen::Vector3i centre = im.pixel(32, 24);
      EXPECT_EQ(centre, Eigen::Vector3i(255, 0, 0)) << "near_first " << near_first;
      EXPECT_EQ(im.pixel(0, 0), Eigen::Vector3i(255, 255, 255));  // background in the corner
    }
  }
}

TEST(Render, PerspectiveMakesTheFarTriangleSmaller) {
  RowMatrix3d V(0, 3), C(0, 3);
  RowMatrix3i F(0, 3);
  add_triangle(V, F, C, -2.0, Eigen::Vector3d(0, 0, 1));
  auto coverage = [&](io::Camera::Projection p) {
    const io::Image im = io::render_mesh(V, F, RowMatrix3d(), C, front_camera(p), flat_options(80, 80));
    int n = 0;
    for (int y = 0; y < im.height; ++y)
      for (int x = 0; x < im.width; ++x) n += im.pixel(x, y) == Eigen::Vector3i(0, 0, 255) ? 1 : 0;
    return n;
  };
  const int ortho = coverage(io::Camera::Projection::orthographic);
  const int persp = coverage(io::Camera::Projection::perspective);
  // Orthographic: the triangle covers 0.9 * 1.8 / 4 of the view, independent of its depth.
  EXPECT_NEAR(ortho, 0.405 * 80 * 80, 0.03 * 80 * 80);
  EXPECT_LT(persp, ortho);
  EXPECT_GT(persp, 0);
}

TEST(Render, ColourMapEndsAndKnownValues) {
  // Viridis runs from dark purple (68, 1, 84) to yellow (253, 231, 37).
  const Eigen::Vector3d v0 = io::colour_at(0.0, io::ColourMap::viridis) * 255.0;
  const Eigen::Vector3d v1 = io::colour_at(1.0, io::ColourMap::viridis) * 255.0;
  EXPECT_LT((v0 - Eigen::Vector3d(68, 1, 84)).cwiseAbs().maxCoeff(), 4.0) << v0.transpose();
  EXPECT_LT((v1 - Eigen::Vector3d(253, 231, 37)).cwiseAbs().maxCoeff(), 4.0) << v1.transpose();
  // Turbo starts dark blue-purple and ends dark red.
  const Eigen::Vector3d t0 = io::colour_at(0.0, io::ColourMap::turbo) * 255.0;
  const Eigen::Vector3d t1 = io::colour_at(1.0, io::ColourMap::turbo) * 255.0;
  EXPECT_GT(t0.z(), t0.x());
  EXPECT_GT(t1.x(), 3 * t1.z());
  // Clamping and the scale.
  EXPECT_EQ(io::colour_at(-3.0, io::ColourMap::viridis), io::colour_at(0.0, io::ColourMap::viridis));
  EXPECT_EQ(io::colour_at(7.0, io::ColourMap::viridis), io::colour_at(1.0, io::ColourMap::viridis));
  io::ColourScale s;
  s.min = 1.0;
  s.max = 3.0;
  const RowMatrix3d C = io::colour_values({1.0, 2.0, 3.0, std::nan(""), 10.0}, s);
  ASSERT_EQ(C.rows(), 5);
  EXPECT_LT((C.row(1).transpose() - io::colour_at(0.5, s.map)).norm(), 1e-12);
  EXPECT_LT((C.row(3).transpose() - s.no_data).norm(), 1e-12);
  EXPECT_LT((C.row(4).transpose() - io::colour_at(1.0, s.map)).norm(), 1e-12);
  // Viridis lightness rises monotonically (perceptual ordering of distances).
  double last = -1;
  for (int i = 0; i <= 20; ++i) {
    const Eigen::Vector3d c = io::colour_at(i / 20.0, io::ColourMap::viridis);
    const double lum = 0.2126 * c.x() + 0.7152 * c.y() + 0.0722 * c.z();
    EXPECT_GT(lum, last);
    last = lum;
  }
}

TEST(Render, MappedValueReachesThePixel) {
  RowMatrix3d V(0, 3), C(0, 3);
  RowMatrix3i F(0, 3);
  io::ColourScale s;
  s.max = 2.0;
  const RowMatrix3d colour = io::colour_values({1.5}, s);
  add_triangle(V, F, C, 0.0, colour.row(0).transpose());
  const io::Image im = io::render_mesh(V, F, RowMatrix3d(), C, front_camera(io::Camera::Projection::orthographic),
                                       flat_options(40, 40));
  const Eigen::Vector3i expect = (colour.row(0).transpose() * 255.0).array().round().cast<int>();
  EXPECT_EQ(im.pixel(20, 20), expect);
}

TEST(Render, ShadedSphereIsNotBlankAndPngRoundTrips) {
  const Mesh sphere = test::make_sphere(10.0, 3);
  const io::Camera cam = io::frame_points(sphere.V, Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitY());
  io::RenderOptions o;
  o.width = 120;
  o.height = 90;
  const io::Image im = io::render_mesh(sphere.V, sphere.F, RowMatrix3d(), RowMatrix3d(), cam, o);
  int fg = 0, lo = 255, hi = 0;
  for (int y = 0; y < im.height; ++y)
    for (int x = 0; x < im.width; ++x) {
      const Eigen::Vector3i p = im.pixel(x, y);
      if (p != Eigen::Vector3i(255, 255, 255)) {
        ++fg;
        lo = std::min(lo, p.x());
        hi = std::max(hi, p.x());
      }
    }
  // The framed sphere is a disc of diameter 0.9 * 90 px: about 5000 pixels.
  EXPECT_NEAR(fg, M_PI * 40.5 * 40.5, 300);
  EXPECT_GT(hi - lo, 60);  // smooth shading varies over the sphere
  const auto png = io::encode_png(im);
  ASSERT_GT(png.size(), 8u);
  EXPECT_EQ(png[1], 'P');
  const io::Image back = io::decode_png(png, "sphere.png");
  EXPECT_EQ(back.width, 120);
  EXPECT_EQ(back.height, 90);
  EXPECT_EQ(back.rgb, im.rgb);  // lossless
}

TEST(Render, ColourBarRunsFromMinAtTheBottomToMaxAtTheTop) {
  io::ColourScale s;
  s.max = 2.0;
  const io::Image bar = io::colour_bar(s, 200);
  EXPECT_EQ(bar.height, 200);
  EXPECT_GT(bar.width, 40);
  const Eigen::Vector3i top = bar.pixel(15, 23), bottom = bar.pixel(15, 187);
  const Eigen::Vector3i top_expect = (io::colour_at(1.0, s.map) * 255).array().round().cast<int>();
  const Eigen::Vector3i bottom_expect = (io::colour_at(0.0, s.map) * 255).array().round().cast<int>();
  EXPECT_LE((top - top_expect).cwiseAbs().maxCoeff(), 6);
  EXPECT_LE((bottom - bottom_expect).cwiseAbs().maxCoeff(), 6);
  // Tick labels are drawn in black to the right of the bar.
  int dark = 0;
  for (int y = 0; y < bar.height; ++y)
    for (int x = 36; x < bar.width; ++x) dark += bar.pixel(x, y).maxCoeff() < 100 ? 1 : 0;
  EXPECT_GT(dark, 30);
}

TEST(Render, HconcatPlacesImagesSideBySide) {
  const io::Image a(10, 20, Eigen::Vector3d(1, 0, 0)), b(5, 8, Eigen::Vector3d(0, 1, 0));
  const io::Image c = io::hconcat({a, b}, 3);
  EXPECT_EQ(c.width, 18);
  EXPECT_EQ(c.height, 20);
  EXPECT_EQ(c.pixel(0, 19), Eigen::Vector3i(255, 0, 0));
  EXPECT_EQ(c.pixel(11, 0), Eigen::Vector3i(255, 255, 255));
  EXPECT_EQ(c.pixel(13, 7), Eigen::Vector3i(0, 255, 0));
  EXPECT_EQ(c.pixel(13, 8), Eigen::Vector3i(255, 255, 255));
}

TEST(Render, BadInputIsAnError) {
  const Mesh sphere = test::make_sphere(1.0, 1);
  const io::Camera cam = io::frame_points(sphere.V, Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitY());
  RowMatrix3d wrong_colours(3, 3);
  wrong_colours.setZero();
  EXPECT_THROW(io::render_mesh(sphere.V, sphere.F, RowMatrix3d(), wrong_colours, cam), InvalidInputError);
  io::RenderOptions o;
  o.width = 0;
  EXPECT_THROW(io::render_mesh(sphere.V, sphere.F, RowMatrix3d(), RowMatrix3d(), cam, o), InvalidInputError);
  RowMatrix3i F = sphere.F;
  F(0, 0) = 9999;
  EXPECT_THROW(io::render_mesh(sphere.V, F, RowMatrix3d(), RowMatrix3d(), cam), InvalidInputError);
  EXPECT_THROW(io::decode_png({1, 2, 3, 4}, "junk.png"), IoError);
  EXPECT_THROW(io::encode_png(io::Image()), InvalidInputError);
  EXPECT_THROW(io::frame_points(RowMatrix3d(0, 3), Eigen::Vector3d::UnitZ(), Eigen::Vector3d::UnitY()), InvalidInputError);
}
