// PLY round trips (binary and ASCII), ScanNet-style meshes with axis alignment, scene JSON.
#include "insightmap/spatial/ply.hpp"
#include "insightmap/spatial/procedural.hpp"
#include "insightmap/spatial/renderer.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <limits>

#include <unistd.h>

namespace sp = insightmap::spatial;
namespace fs = std::filesystem;

namespace {
const std::string kData = std::string(INSIGHTMAP_TEST_DATA) + "/spatial-sim/";

fs::path tmp_dir() {
  const fs::path d = fs::temp_directory_path() / ("insightmap-test-sim-ply-" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

void expect_same_mesh(const sp::Scene& a, const sp::Scene& b) {
  ASSERT_EQ(a.vertices.size(), b.vertices.size());
  ASSERT_EQ(a.triangles.size(), b.triangles.size());
  for (std::size_t i = 0; i < a.vertices.size(); ++i) {
    ASSERT_EQ(a.vertices[i], b.vertices[i]) << "vertex " << i;
    ASSERT_EQ(a.colours[i], b.colours[i]) << "colour " << i;
  }
  for (std::size_t i = 0; i < a.triangles.size(); ++i) {
    ASSERT_EQ(a.triangles[i], b.triangles[i]) << "triangle " << i;
    ASSERT_EQ(a.face_instance[i], b.face_instance[i]) << "face id " << i;
  }
}
}  // namespace

TEST(Ply, BinaryAndAsciiRoundTripsAreExact) {
  const sp::Scene s = sp::generate_apartment(5);
  const fs::path d = tmp_dir();
  for (auto fmt : {sp::PlyFormat::binary_little_endian, sp::PlyFormat::ascii}) {
    const std::string p = (d / (fmt == sp::PlyFormat::ascii ? "a.ply" : "b.ply")).string();
    sp::write_ply(p, s, fmt);
    EXPECT_FALSE(fs::exists(p + ".tmp"));
    sp::Scene r;
    sp::read_ply(p, r);
    expect_same_mesh(s, r);
  }
  fs::remove_all(d);
}

TEST(Ply, AsciiPolygonsAreTriangulatedAndFloatColoursScaled) {
  const fs::path d = tmp_dir();
  const std::string p = (d / "quad.ply").string();
  {
    std::ofstream out(p);
    out << "ply\nformat ascii 1.0\nelement vertex 4\nproperty double x\nproperty double y\nproperty double z\n"
           "property float red\nproperty float green\nproperty float blue\nelement face 1\n"
           "property list uchar uint vertex_index\nproperty int objectId\nelement camera 1\nproperty float fov\n"
           "end_header\n0 0 0 1 0 0\n1 0 0 0 1 0\n1 1 0 0 0 1\n0 1 0 0.5 0.5 0.5\n4 0 1 2 3 9\n60\n";
  }
  sp::Scene s;
  sp::read_ply(p, s);
  ASSERT_EQ(s.triangles.size(), 2u);
  EXPECT_EQ(s.triangles[0], Eigen::Vector3i(0, 1, 2));
  EXPECT_EQ(s.triangles[1], Eigen::Vector3i(0, 2, 3));
  EXPECT_EQ(s.face_instance[1], 9);
  EXPECT_EQ(s.colours[0], (sp::Rgb8{255, 0, 0}));
  EXPECT_EQ(s.colours[3], (sp::Rgb8{128, 128, 128}));
  fs::remove_all(d);
}

TEST(Ply, ErrorsNameTheFileAndProblem) {
  const fs::path d = tmp_dir();
  sp::Scene s;
  try {
    sp::read_ply((d / "missing.ply").string(), s);
    FAIL() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("missing.ply"), std::string::npos);
  }
  const std::string trunc = (d / "trunc.ply").string();
  {
    std::ofstream out(trunc, std::ios::binary);
    out << "ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nproperty float y\n"
           "property float z\nend_header\n" << std::string(20, '\0');
  }
  try {
    sp::read_ply(trunc, s);
    FAIL() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("truncated"), std::string::npos) << e.what();
  }
  const std::string oob = (d / "oob.ply").string();
  {
    std::ofstream out(oob);
    out << "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
           "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 5\n";
  }
  EXPECT_THROW(sp::read_ply(oob, s), std::runtime_error);
  fs::remove_all(d);
}

TEST(Ply, ScanNetMeshLoadsWithAxisAlignment) {
  sp::Scene raw;
  sp::read_ply(kData + "scene0000_00_vh_clean_2.ply", raw);
  ASSERT_EQ(raw.vertices.size(), 8u);
  ASSERT_EQ(raw.triangles.size(), 12u);
  EXPECT_EQ(raw.colours[3], (sp::Rgb8{30, 23, 197}));  // alpha ignored, RGB kept

  const auto M = sp::read_scannet_axis_alignment(kData + "scene0000_00.txt");
  ASSERT_TRUE(M.has_value());
  EXPECT_FLOAT_EQ((*M)(0, 1), -1.0f);  // row-major
  EXPECT_FLOAT_EQ((*M)(1, 3), -2.0f);

  const sp::Scene s = sp::load_scannet_scene(kData + "scene0000_00_vh_clean_2.ply", kData + "scene0000_00.txt");
  EXPECT_EQ(s.id, "scene0000_00");
  for (std::size_t i = 0; i < raw.vertices.size(); ++i) {
    const Eigen::Vector3f& p = raw.vertices[i];
    // Rotation +90 deg about z: (x, y) -> (-y, x), then the translation.
    const Eigen::Vector3f want(-p.y() + 1.5f, p.x() - 2.0f, p.z() + 0.1f);
    EXPECT_NEAR((s.vertices[i] - want).norm(), 0.0f, 1e-6f) << i;
  }
  ASSERT_EQ(s.floors.size(), 1u);
  EXPECT_NEAR(s.floors[0].z, 0.1f, 1e-6f);
  EXPECT_NEAR(s.floors[0].height, 0.5f, 1e-6f);

  // No axisAlignment line: vertices stay as in the file.
  const sp::Scene u = sp::load_scannet_scene(kData + "scene0000_00_vh_clean_2.ply", kData + "scene0001_00.txt");
  expect_same_mesh(raw, u);
  EXPECT_FALSE(sp::read_scannet_axis_alignment(kData + "scene0001_00.txt").has_value());
  try {
    sp::read_scannet_axis_alignment(kData + "bad_alignment.txt");
    FAIL() << "no throw";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("7 numbers"), std::string::npos) << e.what();
  }
}

TEST(Ply, AlignedScanNetMeshRendersAtTheAnalyticDepth) {
  // After alignment the box spans x in [0.5, 1.5], y in [-2, 0], z in [0.1, 0.6].
  const sp::Scene s = sp::load_scannet_scene(kData + "scene0000_00_vh_clean_2.ply", kData + "scene0000_00.txt");
  sp::Renderer r(s);
  const auto k = sp::CameraIntrinsics::from_hfov(33, 33, 40.0f);
  const float pi = 3.14159265f;
  const auto f = r.render_one(sp::T_world_cam_from_pose({3.0f, -1.0f, 0.0f}, pi, 0.35f), k);  // looks along -x
  EXPECT_NEAR(f.depth.at<float>(16, 16), 1.5f, 1e-5f);
  EXPECT_EQ(f.instance.at<int>(16, 16), 0);
  EXPECT_EQ(f.depth.at<float>(0, 16), 0.0f);  // above the box: nothing
}

TEST(SceneJson, TablesRoundTrip) {
  const sp::Scene s = sp::generate_apartment(8);
  const fs::path d = tmp_dir();
  const std::string p = (d / "scene.json").string();
  sp::save_scene_json(s, p);
  sp::Scene r;
  sp::load_scene_json(p, r);
  EXPECT_EQ(r.id, s.id);
  ASSERT_EQ(r.objects.size(), s.objects.size());
  ASSERT_EQ(r.rooms.size(), s.rooms.size());
  for (std::size_t i = 0; i < s.objects.size(); ++i) {
    EXPECT_EQ(r.objects[i].id, s.objects[i].id);
    EXPECT_EQ(r.objects[i].category, s.objects[i].category);
    EXPECT_EQ(r.objects[i].colours, s.objects[i].colours);
    EXPECT_EQ(r.objects[i].description, s.objects[i].description);
    EXPECT_NEAR((r.objects[i].box_min - s.objects[i].box_min).norm(), 0.0f, 1e-6f);
    EXPECT_EQ(r.objects[i].room_id, s.objects[i].room_id);
  }
  for (std::size_t i = 0; i < s.rooms.size(); ++i) {
    EXPECT_EQ(r.rooms[i].type, s.rooms[i].type);
    EXPECT_NEAR((r.rooms[i].box_max - s.rooms[i].box_max).norm(), 0.0f, 1e-6f);
  }
  fs::remove_all(d);
}

// Issue 18: a hostile header or hostile values are named errors, never a huge allocation or a
// double cast out of range.
TEST(Ply, HostileCountsAndValuesAreNamedErrors) {
  const fs::path d = tmp_dir();
  const auto expect_error = [&](const std::string& name, const std::string& body, const std::string& want) {
    const std::string p = (d / name).string();
    {
      std::ofstream out(p, std::ios::binary);
      out << body;
    }
    sp::Scene s;
    try {
      sp::read_ply(p, s);
      ADD_FAILURE() << name << ": no throw";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(want), std::string::npos) << name << ": " << e.what();
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << name << ": " << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << name << ": " << typeid(e).name() << " " << e.what();
    }
  };
  const std::string xyz = "property float x\nproperty float y\nproperty float z\n";
  // 2^40 vertices declared, 12 bytes present: rejected before anything is sized by the count.
  expect_error("huge.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 1099511627776\n" + xyz +
                               "end_header\n" + std::string(12, '\0'),
               "declares 1099511627776 entries");
  expect_error("negative.ply", "ply\nformat ascii 1.0\nelement vertex -1\n" + xyz + "end_header\n0 0 0\n",
               "truncated");
  const std::string tri = "ply\nformat ascii 1.0\nelement vertex 3\n" + xyz + "element face 1\n";
  const std::string verts = "0 0 0\n1 0 0\n0 1 0\n";
  expect_error("index.ply", tri + "property list uchar int vertex_indices\nend_header\n" + verts + "3 0 1 1e300\n",
               "references vertex 1e+300 of 3");
  {
    // Binary: a float list size that is NaN.
    std::string body = "ply\nformat binary_little_endian 1.0\nelement vertex 3\n" + xyz +
                       "element face 1\nproperty list float int vertex_indices\nend_header\n";
    const float v[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    const float n = std::numeric_limits<float>::quiet_NaN();
    const std::int32_t idx[3] = {0, 1, 2};
    body.append(reinterpret_cast<const char*>(v), sizeof v);
    body.append(reinterpret_cast<const char*>(&n), sizeof n);
    body.append(reinterpret_cast<const char*>(idx), sizeof idx);
    expect_error("nan.ply", body, "face 0 list size nan");
  }
  expect_error("fraction.ply", tri + "property list float int vertex_indices\nend_header\n" + verts + "2.5 0 1 2\n",
               "face 0 list size 2.5");
  expect_error("instance.ply",
               tri + "property list uchar int vertex_indices\nproperty double objectId\nend_header\n" + verts +
                   "3 0 1 2 1e12\n",
               "instance id 1e+12 outside int32");
  // The last value of an ASCII file needs no separator.
  {
    const std::string p = (d / "tight.ply").string();
    std::ofstream(p, std::ios::binary) << "ply\nformat ascii 1.0\nelement vertex 1\n" + xyz + "end_header\n0 0 0";
    sp::Scene s;
    sp::read_ply(p, s);
    EXPECT_EQ(s.vertices.size(), 1u);
  }
  fs::remove_all(d);
}
