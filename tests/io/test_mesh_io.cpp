#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/topology.hpp"
#include "support/fixtures.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <limits>
#include <map>
#include <random>
#include <string>

using namespace superpose;

namespace {

std::string write(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return path;
}

template <typename T>
void put(std::string& s, T v, bool big_endian = false) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (big_endian) std::reverse(b, b + sizeof(T));
  s.append(b, sizeof(T));
}

// A unit square as two triangles plus one more vertex and a triangle: 5 vertices, 3 faces in PLY order.
const double kV[5][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0.5, 0.5, 1.25}};
const int kF[3][3] = {{0, 1, 2}, {0, 2, 3}, {2, 4, 3}};

// Binary PLY of kV/kF with float xyz and "uchar int" lists, or with the options below.
struct PlySpec {
  bool big_endian = false;
  bool doubles = false;          // double xyz instead of float
  bool extra_props = false;      // a ushort before x, a uchar after z and an int flag on each face (the general path)
  long long claim_vertices = 5;  // what the header says
  long long claim_faces = 3;
  size_t cut = 0;                // drop this many bytes at the end
  double poison = 0;             // when non-zero, vertex 3's y coordinate
  int bad_index = -1;            // when >= 0, face 1's last index
};
std::string ply_binary(const PlySpec& s) {
  std::string h = "ply\nformat ";
  h += s.big_endian ? "binary_big_endian" : "binary_little_endian";
  h += " 1.0\ncomment made by test_mesh_io\nelement vertex " + std::to_string(s.claim_vertices) + "\n";
  if (s.extra_props) h += "property ushort quality\n";
  const char* t = s.doubles ? "double" : "float";
  h += std::string("property ") + t + " x\nproperty " + t + " y\nproperty " + t + " z\n";
  if (s.extra_props) h += "property uchar red\n";
  h += "element face " + std::to_string(s.claim_faces) + "\nproperty list uchar int vertex_indices\n";
  if (s.extra_props) h += "property int flags\n";
  h += "end_header\n";
  std::string d = h;
  for (int i = 0; i < 5; ++i) {
    if (s.extra_props) put<uint16_t>(d, 7, s.big_endian);
    for (int k = 0; k < 3; ++k) {
      const double x = (i == 3 && k == 1 && s.poison != 0) ? s.poison : kV[i][k];
      if (s.doubles) put<double>(d, x, s.big_endian);
      else put<float>(d, static_cast<float>(x), s.big_endian);
    }
    if (s.extra_props) put<uint8_t>(d, 200);
  }
  for (int f = 0; f < 3; ++f) {
    put<uint8_t>(d, 3);
    for (int k = 0; k < 3; ++k) put<int32_t>(d, (f == 1 && k == 2 && s.bad_index >= 0) ? s.bad_index : kF[f][k], s.big_endian);
    if (s.extra_props) put<int32_t>(d, -1, s.big_endian);
  }
  d.resize(d.size() - s.cut);
  return d;
}

void expect_kv_kf(const Mesh& m) {
  ASSERT_EQ(m.num_vertices(), 5);
  ASSERT_EQ(m.num_faces(), 3);
  for (int i = 0; i < 5; ++i)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(m.V(i, k), kV[i][k]) << i << "," << k;
  for (int f = 0; f < 3; ++f)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(m.F(f, k), kF[f][k]) << f << "," << k;
}

// read_mesh(path) must throw IoError whose message names the file and contains every part.
void expect_io_error(const std::string& path, std::initializer_list<const char*> parts) {
  try {
    const Mesh m = io::read_mesh(path);
    ADD_FAILURE() << path << ": read without error (" << m.num_vertices() << " vertices)";
  } catch (const IoError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path), std::string::npos) << "message does not name the file: " << msg;
    for (const char* p : parts) EXPECT_NE(msg.find(p), std::string::npos) << "'" << p << "' not in: " << msg;
  }
}

}  // namespace

TEST(MeshIo, ObjAndPlyRoundTripBitExact) {
  Mesh m = test::make_head(10, 20, 1, 0.3);
  m.V.array() += 1500.123456789;
  const std::string d = test::temp_dir("meshio");
  io::write_obj(d + "/a.obj", m);
  io::write_ply(d + "/a.ply", m);
  const Mesh a = io::read_mesh(d + "/a.obj"), b = io::read_mesh(d + "/a.ply");
  EXPECT_EQ(a.V, m.V);
  EXPECT_EQ(b.V, m.V);
  EXPECT_EQ(a.F, m.F);
  EXPECT_EQ(b.F, m.F);
}

// ------------------------------------------------------------------------------------------ good input
TEST(MeshIo, ObjFaceFormsNegativeIndicesFansAndUvs) {
  const std::string d = test::temp_dir("obj");
  // Every face form: v, v/vt, v/vt/vn, v//vn; negative (relative) indices; a quad and a pentagon fanned.
  const std::string obj =
      "# a comment\r\n"
      "mtllib x.mtl\n"
      "o thing\n"
      "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0.5 0 0.1 0.2 0.3\n"
      "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5\n"
      "vn 0 0 1\n"
      "g group\nusemtl m\ns 1\n"
      "f 1/1 2/2 3/3 4/4\n"              // quad -> (0,1,2) (0,2,3)
      "f -4/-5/1 -1/-1/1 -3/-3/1\n"      // negative: v 2,5,3 -> (1,4,2); vt 1,5,3
      "f 1/1/1 2/2/1 5/5/1 3/3/1 4/4/1   # pentagon with a trailing comment\n";
  io::ReadMeshOptions keep;  // the pentagon's last triangle repeats the quad's second: kept here
  keep.drop_degenerate_faces = false;
  const Mesh m = io::read_mesh(write(d + "/a.obj", obj), keep);
  ASSERT_EQ(m.num_vertices(), 5);
  EXPECT_EQ(m.V(4, 0), 2.0);
  EXPECT_EQ(m.V(4, 1), 0.5);
  ASSERT_EQ(m.num_faces(), 2 + 1 + 3);
  const int expect_f[6][3] = {{0, 1, 2}, {0, 2, 3}, {1, 4, 2}, {0, 1, 4}, {0, 4, 2}, {0, 2, 3}};
  for (int f = 0; f < 6; ++f)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(m.F(f, k), expect_f[f][k]) << "face " << f;
  ASSERT_TRUE(m.has_uvs());
  ASSERT_EQ(m.UV.rows(), 5);
  EXPECT_EQ(m.UV(4, 0), 0.5);
  EXPECT_EQ(m.UV(4, 1), 0.0);  // "vt u" defaults v to 0
  EXPECT_EQ(m.FUV(2, 0), 0);
  EXPECT_EQ(m.FUV(2, 1), 4);
  EXPECT_EQ(m.FUV(2, 2), 2);
  EXPECT_TRUE(m.has_normals());
  EXPECT_NEAR(m.N(0, 2), 1.0, 1e-12);  // recomputed, the plane z = 0 seen from +z

  // A face without texture indices: the UVs cannot be kept for the whole mesh.
  const Mesh n = io::read_mesh(write(d + "/b.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/1 3/1\nf 1//1 3 2\n"), keep);
  EXPECT_EQ(n.num_faces(), 2);
  EXPECT_FALSE(n.has_uvs());

  // UVs survive a write and read.
  io::write_obj(d + "/c.obj", m);
  const Mesh r = io::read_mesh(d + "/c.obj", keep);
  ASSERT_TRUE(r.has_uvs());
  EXPECT_EQ(r.UV, m.UV);
  EXPECT_EQ(r.FUV, m.FUV);
  EXPECT_EQ(r.F, m.F);
}

TEST(MeshIo, PlyAsciiWithExtraPropertiesAndPolygons) {
  const std::string d = test::temp_dir("plya");
  const std::string ply =
      "ply\r\nformat ascii 1.0\r\ncomment x\r\nobj_info y\r\n"
      "element vertex 4\r\nproperty float nx\r\nproperty float x\r\nproperty float y\r\nproperty float z\r\nproperty uchar red\r\n"
      "element face 1\r\nproperty uchar flags\r\nproperty list uchar int vertex_indices\r\nproperty list uchar float texcoord\r\n"
      "element edge 1\r\nproperty int vertex1\r\nproperty int vertex2\r\n"
      "end_header\r\n"
      "9 0 0 0 255\r\n9 1 0 0 255\r\n9 1 1 -2.5e-1 255\r\n9 0 1 0 255\r\n"
      "0 4 0 1 2 3 2 0.5 0.5\r\n"
      "0 1\r\n\r\n";
  const Mesh m = io::read_mesh(write(d + "/a.ply", ply));
  ASSERT_EQ(m.num_vertices(), 4);
  EXPECT_EQ(m.V(2, 2), -0.25);
  EXPECT_EQ(m.V(1, 0), 1.0);  // x is the second property, not nx
  ASSERT_EQ(m.num_faces(), 2);
  EXPECT_EQ(m.F(1, 0), 0);
  EXPECT_EQ(m.F(1, 1), 2);
  EXPECT_EQ(m.F(1, 2), 3);
}

TEST(MeshIo, PlyBinaryLittleAndBigEndianFastAndGeneralPaths) {
  const std::string d = test::temp_dir("plyb");
  int n = 0;
  for (bool be : {false, true})
    for (bool dbl : {false, true})
      for (bool extra : {false, true}) {
        PlySpec s;
        s.big_endian = be;
        s.doubles = dbl;
        s.extra_props = extra;
        SCOPED_TRACE("big_endian " + std::to_string(be) + " doubles " + std::to_string(dbl) + " extra " + std::to_string(extra));
        expect_kv_kf(io::read_mesh(write(d + "/m" + std::to_string(n++) + ".PLY", ply_binary(s))));
      }
  // The binary writer's output (double xyz, float normals) reads back through the general path too.
  Mesh m = test::make_sphere(3.0, 2);
  io::write_ply(d + "/w.ply", m);
  const Mesh r = io::read_mesh(d + "/w.ply");
  EXPECT_EQ(r.V, m.V);
  EXPECT_EQ(r.F, m.F);
}

TEST(MeshIo, OffVariantsCommentsAndPolygons) {
  const std::string d = test::temp_dir("off");
  const Mesh m = io::read_mesh(write(d + "/a.off",
                                     "OFF\n# comment\n5 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 0.5 1.25\n4 0 1 2 3\n3 2 4 3\n"));
  ASSERT_EQ(m.num_vertices(), 5);
  EXPECT_EQ(m.V(4, 2), 1.25);
  ASSERT_EQ(m.num_faces(), 3);
  for (int f = 0; f < 3; ++f)
    for (int k = 0; k < 3; ++k) EXPECT_EQ(m.F(f, k), kF[f][k]);
  // COFF: colours after xyz and after the face indices.
  const Mesh c = io::read_mesh(write(d + "/c.off", "COFF\n3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n3 0 1 2 9 9 9\n"));
  EXPECT_EQ(c.num_faces(), 1);
  EXPECT_EQ(c.V(2, 1), 1.0);
}

TEST(MeshIo, StlAsciiAndBinaryWeldCorners) {
  const std::string d = test::temp_dir("stl");
  const std::string ascii =
      "solid square\n"
      " facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 1 1 0\n  endloop\n endfacet\n"
      " facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 1 0\n   vertex -0 1 0\n  endloop\n endfacet\n"
      "endsolid square\n";
  const Mesh a = io::read_mesh(write(d + "/a.stl", ascii));
  EXPECT_EQ(a.num_vertices(), 4);  // six corners, four positions
  ASSERT_EQ(a.num_faces(), 2);
  EXPECT_EQ(a.F(1, 0), 0);
  EXPECT_EQ(a.F(1, 1), 2);
  EXPECT_EQ(a.F(1, 2), 3);
  // Binary, with an 80-byte header that starts with "solid" as many exporters write.
  std::string b = "solid but binary";
  b.resize(80, ' ');
  put<uint32_t>(b, 3);
  for (int f = 0; f < 3; ++f) {
    for (int k = 0; k < 3; ++k) put<float>(b, 0.0f);
    for (int c = 0; c < 3; ++c)
      for (int k = 0; k < 3; ++k) put<float>(b, static_cast<float>(kV[kF[f][c]][k]));
    put<uint16_t>(b, 0);
  }
  expect_kv_kf(io::read_mesh(write(d + "/b.stl", b)));
}

// ------------------------------------------------------------------------------------------ bad input
TEST(MeshIoErrors, MissingFolderEmptyAndUnknownFormat) {
  const std::string d = test::temp_dir("bad");
  for (const char* ext : {"obj", "ply", "off", "stl"}) {
    SCOPED_TRACE(ext);
    expect_io_error(d + "/missing." + ext, {"cannot open", "No such file"});
    expect_io_error(write(d + "/empty." + std::string(ext), ""), {"empty file"});
  }
  std::filesystem::create_directories(d + "/folder.ply");
  expect_io_error(d + "/folder.ply", {"is a folder"});
  expect_io_error(write(d + "/mesh.fbx", "v 0 0 0\n"), {"unknown mesh format '.fbx'"});
  expect_io_error(write(d + "/mesh", "v 0 0 0\n"), {"no file extension"});
  std::filesystem::create_directories(d + "/dir.v2");
  expect_io_error(write(d + "/dir.v2/mesh", "v 0 0 0\n"), {"no file extension"});  // the folder's dot is no extension
}

TEST(MeshIoErrors, GarbageInEveryFormat) {
  const std::string d = test::temp_dir("garbage");
  std::string junk;
  for (int i = 0; i < 3000; ++i) junk.push_back(static_cast<char>((i * 7919) % 251));
  expect_io_error(write(d + "/g.obj", junk), {"binary data"});
  expect_io_error(write(d + "/g.ply", junk), {"not a PLY file"});
  expect_io_error(write(d + "/g.off", junk), {"not an OFF file"});
  expect_io_error(write(d + "/g.stl", junk), {"binary STL header declares", "bytes"});
  expect_io_error(write(d + "/t.obj", "hello world\nthis is not a mesh\n"), {"no vertex ('v') lines", "2 lines"});
  expect_io_error(write(d + "/t.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nbanana\n"),
                  {"header line 5", "unknown header keyword 'banana'"});
  expect_io_error(write(d + "/h.ply", "ply\nformat ascii 1.0\nelement vertex 1\n"), {"no 'end_header'"});
  expect_io_error(write(d + "/f.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n"), {"unknown PLY format"});
  expect_io_error(write(d + "/xy.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n"),
                  {"lacks an x, y or z"});
  expect_io_error(write(d + "/t.off", "NOT AN OFF FILE\n"), {"not an OFF file", "'NOT'"});
  expect_io_error(write(d + "/t.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nendloop\nendfacet\n"),
                  {"facet 0", "2 vertices"});
  expect_io_error(write(d + "/s.stl", "solid empty\nendsolid empty\n"), {"no facets"});
  expect_io_error(write(d + "/u.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\n"), {"truncated"});
  expect_io_error(write(d + "/c.obj", "v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"), {"line 1", "2 coordinates"});
  expect_io_error(write(d + "/x.obj", "v 0 0 0\nv 1 0 zero\n"), {"line 2", "bad vertex coordinate 'zero'"});
  expect_io_error(write(d + "/p.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n"), {"line 4", "2 vertices"});
  expect_io_error(write(d + "/pts.obj", "v 0 0 0\nv 1 0 0\n"), {"no faces"});
}

TEST(MeshIoErrors, TruncatedBinaryPlyCutMidFace) {
  const std::string d = test::temp_dir("trunc");
  for (bool extra : {false, true}) {
    PlySpec s;
    s.extra_props = extra;
    s.cut = 6;  // inside the last face's indices
    expect_io_error(write(d + "/cut" + std::to_string(extra) + ".ply", ply_binary(s)),
                    {"ends inside face 2", "truncated file", "3 faces"});
  }
  PlySpec s;
  s.cut = 3 * 13 + 5;  // all the faces and part of the last vertex
  expect_io_error(write(d + "/cutv.ply", ply_binary(s)), {"5 vertices and 3 faces", "truncated"});
}

TEST(MeshIoErrors, HeaderCountsTheDataDoesNotHold) {
  const std::string d = test::temp_dir("lie");
  PlySpec more_v;
  more_v.claim_vertices = 7;  // two more vertices than the data: the faces run short
  expect_io_error(write(d + "/v.ply", ply_binary(more_v)), {"7 vertices", "face 0"});
  PlySpec more_f;
  more_f.claim_faces = 5;
  expect_io_error(write(d + "/f.ply", ply_binary(more_f)), {"ends inside face 3", "5 faces"});
  PlySpec huge;
  huge.claim_vertices = 100000000;  // must not allocate gigabytes before failing
  expect_io_error(write(d + "/huge.ply", ply_binary(huge)), {"100000000 vertices", "only", "bytes follow the header"});
  PlySpec fewer;
  fewer.claim_faces = 2;
  expect_io_error(write(d + "/less.ply", ply_binary(fewer)), {"13 bytes of data after the last element", "2 faces"});
  expect_io_error(write(d + "/a.ply", "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                                      "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"),
                  {"ends inside face 0", "4 vertices"});
  expect_io_error(write(d + "/b.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                                      "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"
                                      "3 0 2 1\n"),
                  {"continues after the last element", "line 14"});
  // An element without properties holds no data, whatever its count: read at once.
  const Mesh e = io::parse_ply("ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                               "property float z\nelement nothing 700000000\nelement face 1\n"
                               "property list uchar int vertex_indices\nend_header\n" + std::string(36, '\0') +
                               std::string("\x03\x00\x00\x00\x00\x01\x00\x00\x00\x02\x00\x00\x00", 13), "e.ply");
  EXPECT_EQ(e.num_faces(), 1);
  EXPECT_EQ(e.F(0, 2), 2);
  expect_io_error(write(d + "/a.off", "OFF\n9 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"), {"9 vertices"});
  expect_io_error(write(d + "/b.off", "OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"), {"ends inside face 1", "2 faces"});
  expect_io_error(write(d + "/c.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 2 1\n"), {"continues after the last face"});
  expect_io_error(write(d + "/d.off", "OFF\n300000 1 0\n0 0 0\n"), {"300000 vertices", "more than"});
  std::string stl(80, ' ');
  put<uint32_t>(stl, 1000);
  stl += std::string(50, '\0');
  expect_io_error(write(d + "/a.stl", stl), {"1000 triangles", "50084 bytes", "134 bytes"});
}

TEST(MeshIoErrors, NonFiniteCoordinates) {
  const std::string d = test::temp_dir("nan");
  expect_io_error(write(d + "/a.obj", "v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n"), {"line 2", "non-finite", "vertex 1"});
  expect_io_error(write(d + "/b.obj", "v 0 0 0\nv 1 1e999 0\nv 0 1 0\nf 1 2 3\n"), {"line 2", "non-finite", "inf"});
  expect_io_error(write(d + "/c.obj", "v 0 0 -inf\n"), {"line 1", "non-finite"});
  for (bool be : {false, true})
    for (bool dbl : {false, true}) {
      PlySpec s;
      s.big_endian = be;
      s.doubles = dbl;
      s.poison = std::numeric_limits<double>::quiet_NaN();
      expect_io_error(write(d + "/n" + std::to_string(be) + std::to_string(dbl) + ".ply", ply_binary(s)), {"vertex 3", "non-finite"});
      s.extra_props = true;
      s.poison = -std::numeric_limits<double>::infinity();
      expect_io_error(write(d + "/i" + std::to_string(be) + std::to_string(dbl) + ".ply", ply_binary(s)), {"vertex 3", "-inf"});
    }
  expect_io_error(write(d + "/a.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                                      "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 NaN 0\n0 1 0\n3 0 1 2\n"),
                  {"vertex 1", "non-finite"});
  expect_io_error(write(d + "/a.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 inf 0\n3 0 1 2\n"), {"vertex 2", "non-finite"});
  expect_io_error(write(d + "/a.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex nan 0 0\nvertex 0 1 0\n"
                                      "endloop\nendfacet\nendsolid\n"),
                  {"line 5", "non-finite"});
  std::string stl(80, ' ');
  put<uint32_t>(stl, 2);
  for (int f = 0; f < 2; ++f) {
    for (int k = 0; k < 12; ++k) put<float>(stl, (f == 1 && k == 7) ? std::numeric_limits<float>::quiet_NaN() : static_cast<float>(k % 4));
    put<uint16_t>(stl, 0);
  }
  expect_io_error(write(d + "/b.stl", stl), {"facet 1", "non-finite"});
}

TEST(MeshIoErrors, FaceIndexOutOfRange) {
  const std::string d = test::temp_dir("range");
  expect_io_error(write(d + "/a.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n"), {"line 4", "face index 4 out of range", "3 vertices"});
  expect_io_error(write(d + "/b.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -4 2 3\n"), {"line 4", "face index -4 out of range"});
  expect_io_error(write(d + "/c.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 2 3\n"), {"line 4", "bad face index '0'"});
  expect_io_error(write(d + "/d.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2/2 3/1\n"), {"line 5", "texture index 2 out of range"});
  for (bool be : {false, true})
    for (bool extra : {false, true}) {
      PlySpec s;
      s.big_endian = be;
      s.extra_props = extra;
      s.bad_index = 5;
      expect_io_error(write(d + "/r" + std::to_string(be) + std::to_string(extra) + ".ply", ply_binary(s)),
                      {"face 1 uses vertex index 5, out of range", "5 vertices"});
    }
  expect_io_error(write(d + "/a.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                                      "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n"),
                  {"face 0 uses vertex index -1, out of range"});
  expect_io_error(write(d + "/a.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n"), {"face 0 uses vertex index 3, out of range"});
}

TEST(MeshIoErrors, ParseFromMemoryNamesTheGivenName) {
  EXPECT_THROW(io::parse_ply("ply\nformat ascii 1.0\nend_header\n", "memory.ply"), IoError);
  try {
    io::parse_off("OFF\n1 1 0\n0 0 0\n3 0 0 1\n", "scan-7");
    FAIL() << "no error";
  } catch (const IoError& e) {
    EXPECT_EQ(std::string(e.what()).rfind("scan-7: ", 0), 0u) << e.what();
  }
  io::ReadMeshOptions o;
  o.allow_empty = true;
  EXPECT_EQ(io::parse_obj("", "empty.obj", o).num_vertices(), 0);
  EXPECT_EQ(io::parse_obj("v 0 0 0\n", "points.obj", o).num_faces(), 0);
}

TEST(MeshIo, DegenerateAndRepeatedFacesAreDroppedAndReported) {
  // A quad, a face on a repeated vertex, the first face again (reversed) and once more as it was, and a polygon
  // whose fan gives one good and one collapsed triangle; texture indices follow the faces that stay.
  const std::string obj = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
                          "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\nf 2/2 2/2 4/4\nf 3/3 2/2 1/1\nf 1/1 2/2 3/3\nf 1/1 4/4 4/4 2/2\n";
  std::vector<std::string> warnings;
  io::ReadMeshOptions o;
  o.warnings = &warnings;
  const Mesh m = io::parse_obj(obj, "quad.obj", o);
  ASSERT_EQ(m.num_faces(), 3);
  EXPECT_EQ(m.F.row(0), Eigen::RowVector3i(0, 1, 2));
  EXPECT_EQ(m.F.row(1), Eigen::RowVector3i(0, 2, 3));
  EXPECT_EQ(m.F.row(2), Eigen::RowVector3i(0, 3, 1));  // the good half of the fanned polygon
  ASSERT_TRUE(m.has_uvs());
  EXPECT_EQ(m.FUV, m.F);
  ASSERT_EQ(warnings.size(), 1u);
  EXPECT_EQ(warnings[0], "quad.obj: dropped 2 faces with a repeated vertex and 2 faces that repeat an earlier face (of 7 triangles)");
  // Kept when asked; nothing said of a clean mesh.
  io::ReadMeshOptions keep;
  keep.drop_degenerate_faces = false;
  EXPECT_EQ(io::parse_obj(obj, "quad.obj", keep).num_faces(), 7);
  warnings.clear();
  EXPECT_EQ(io::parse_obj("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "t.obj", o).num_faces(), 1);
  EXPECT_TRUE(warnings.empty());
  // Binary PLY the same; a mesh of nothing but degenerate faces is an error that says why.
  const std::string ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                          "element face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 0 1\n3 2 2 2\n";
  try {
    io::parse_ply(ply, "flat.ply");
    FAIL() << "no error";
  } catch (const IoError& e) {
    EXPECT_NE(std::string(e.what()).find("flat.ply: no faces left once the 2 with a repeated vertex or repeating another were dropped"),
              std::string::npos) << e.what();
  }
}

TEST(MeshIoErrors, MutatedFilesFailCleanlyOrReadValidMeshes) {
  // Seeds of every format, then random damage: bytes overwritten, cut, a slice repeated, digits inserted. Every
  // parse must either throw IoError or give a mesh whose indices are in range and coordinates finite.
  std::string stl_bin(80, ' ');
  put<uint32_t>(stl_bin, 3);
  for (int f = 0; f < 3; ++f) {
    for (int k = 0; k < 3; ++k) put<float>(stl_bin, 0.0f);
    for (int c = 0; c < 3; ++c)
      for (int k = 0; k < 3; ++k) put<float>(stl_bin, static_cast<float>(kV[kF[f][c]][k]));
    put<uint16_t>(stl_bin, 0);
  }
  PlySpec be;
  be.big_endian = true;
  be.extra_props = true;
  const std::vector<std::pair<std::string, std::string>> seeds = {
      {"ply", ply_binary(PlySpec{})},
      {"ply", ply_binary(be)},
      {"ply", "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
              "element face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n3 0 2 3\n"},
      {"obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nf 1/1 2/2 3/3\nf -4/1 -2/3 -1/2\n"},
      {"off", "OFF\n4 2 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n3 0 1 2\n4 0 2 3 1\n"},
      {"stl", "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nendloop\nendfacet\nendsolid\n"},
      {"stl", stl_bin},
  };
  std::mt19937 rng(20261214);
  int failures = 0, successes = 0;
  for (const auto& [ext, seed] : seeds)
    for (int trial = 0; trial < 600; ++trial) {
      std::string d = seed;
      const int op = trial % 4;
      auto pos = [&](size_t n) { return n == 0 ? size_t{0} : static_cast<size_t>(rng() % n); };
      if (op == 0) {
        for (int k = 0, n = 1 + static_cast<int>(rng() % 4); k < n && !d.empty(); ++k) d[pos(d.size())] = static_cast<char>(rng());
      } else if (op == 1) {
        d.resize(pos(d.size()));
      } else if (op == 2) {
        const size_t a = pos(d.size()), len = pos(std::min<size_t>(40, d.size() - a) + 1);
        d.insert(pos(d.size()), d.substr(a, len));
      } else {
        d.insert(pos(d.size()), std::to_string(rng() % 100000000) + (rng() % 2 ? " " : "\n"));
      }
      const std::string name = "fuzz." + ext;
      try {
        const Mesh m = ext == "ply" ? io::parse_ply(d, name) : ext == "obj" ? io::parse_obj(d, name)
                       : ext == "off" ? io::parse_off(d, name) : io::parse_stl(d, name);
        ++successes;
        ASSERT_GT(m.num_faces(), 0);
        ASSERT_TRUE(m.V.allFinite());
        ASSERT_GE(m.F.minCoeff(), 0);
        ASSERT_LT(m.F.maxCoeff(), m.num_vertices());
        if (m.has_uvs()) {
          ASSERT_GE(m.FUV.minCoeff(), 0);
          ASSERT_LT(m.FUV.maxCoeff(), m.UV.rows());
        }
      } catch (const IoError& e) {
        ++failures;
        ASSERT_EQ(std::string(e.what()).rfind(name + ": ", 0), 0u) << e.what();
      }
    }
  // Both outcomes occur: damage that the formats tolerate (a changed coordinate) and damage they do not.
  EXPECT_GT(failures, 500);
  EXPECT_GT(successes, 500);
}

// ------------------------------------------------------------------------------------------ topology
TEST(MeshTopology, CheckTopologyFlagsANonManifoldTemplate) {
  Mesh clean = test::make_grid(4, 4, 1.0);
  const TopologyReport ok = check_topology(clean);
  EXPECT_TRUE(ok.manifold()) << ok.summary();
  EXPECT_EQ(ok.num_boundary_loops, 1);
  // A fin: a third face on an interior edge of the grid (one that two faces already share).
  std::map<std::pair<int, int>, int> uses;
  for (Eigen::Index f = 0; f < clean.F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      ++uses[std::minmax(clean.F(f, k), clean.F(f, (k + 1) % 3))];
  int a = -1, b = -1;
  for (const auto& [e, n] : uses)
    if (n == 2) {
      a = e.first;
      b = e.second;
      break;
    }
  ASSERT_GE(a, 0);
  Mesh fin = clean;
  fin.V.conservativeResize(fin.V.rows() + 1, 3);
  fin.V.row(fin.V.rows() - 1) = Eigen::RowVector3d(0.5, 0.5, 3.0);
  fin.F.conservativeResize(fin.F.rows() + 1, 3);
  fin.F.row(fin.F.rows() - 1) = Eigen::RowVector3i(a, b, static_cast<int>(fin.V.rows() - 1));
  const TopologyReport bad = check_topology(fin);
  EXPECT_FALSE(bad.manifold()) << bad.summary();
  EXPECT_EQ(bad.num_non_manifold_edges, 1) << bad.summary();
  // Two grids touching at one vertex (a bow tie): manifold edges, a non-manifold vertex.
  Mesh tie = test::make_grid(2, 2, 1.0);
  const int n = tie.num_vertices();
  Mesh other = tie;
  other.V.rowwise() += Eigen::RowVector3d(1.0, 1.0, 0.0);  // its vertex 0 sits on tie's last vertex
  RowMatrix3d V(2 * n, 3);
  V << tie.V, other.V;
  RowMatrix3i F(2 * tie.num_faces(), 3);
  F << tie.F, (other.F.array() + n).matrix();
  for (Eigen::Index f = tie.num_faces(); f < F.rows(); ++f)
    for (int k = 0; k < 3; ++k)
      if (F(f, k) == n) F(f, k) = n - 1;  // weld the touching corners
  tie.V = V;
  tie.F = F;
  const TopologyReport bow = check_topology(tie);
  EXPECT_FALSE(bow.manifold()) << bow.summary();
  EXPECT_EQ(bow.num_non_manifold_edges, 0) << bow.summary();
  EXPECT_GE(bow.num_non_manifold_vertices, 1) << bow.summary();
}
