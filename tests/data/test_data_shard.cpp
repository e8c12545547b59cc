// Shards round trip exactly (pixels, text, poses, labels), are random access and streamable,
// detect corruption, are written atomically, and the corpus directory reader indexes them.
#include "insightmap/data/shard.hpp"

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <random>
#include <set>

namespace fs = std::filesystem;
using namespace insightmap;

namespace {

cv::Mat noise_image(int w, int h, std::uint64_t seed) {
  cv::Mat m(h, w, CV_8UC3);
  std::mt19937_64 rng(seed);
  for (int r = 0; r < h; ++r)
    for (int c = 0; c < w; ++c)
      for (int k = 0; k < 3; ++k) m.at<cv::Vec3b>(r, c)[k] = static_cast<std::uint8_t>(rng() & 0xff);
  return m;
}

data::Example make_example(int i) {
  data::Example ex;
  ex.task = static_cast<tasks::TaskKind>(i % 4);
  ex.id = "scene/x/" + std::to_string(i);
  ex.scene_id = "gen_000001";
  ex.split = "train";
  ex.instruction = "Walk past the red sofa \"quoted\" and stop by the bed. ü";
  ex.question = "What colour is the lamp?";
  ex.situation = "I am standing by the sink, facing the door.";
  ex.description = "the blue chair next to the table";
  for (int v = 0; v < 1 + i % 3; ++v) {
    tasks::LabelledView lv;
    lv.rgb = noise_image(20 + v, 16, 100 * i + v);
    lv.label = v + 1;
    lv.position_world = Eigen::Vector3f(0.1f * v + 1.0f / 3.0f, -2.7f, 0.0f);
    lv.yaw = 0.123456789f * v;
    ex.views.push_back(lv);
    Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
    T.linear() = Eigen::AngleAxisf(0.7f + v, Eigen::Vector3f(0.2f, 0.3f, 1.0f).normalized()).toRotationMatrix();
    T.translation() = Eigen::Vector3f(1.0f / 7.0f, 2.0f, 1.25f);
    ex.view_poses.push_back(T);
  }
  if (ex.task == tasks::TaskKind::navigation) ex.current = noise_image(32, 24, 7 + i);
  ex.map.rgb = noise_image(16, 16, 9 + i);
  ex.map.variant = tasks::MapVariant::full;
  for (const auto& v : ex.views) ex.map.drawn_labels.push_back(v.label);
  ex.action = {tasks::Action::turn_left, 2};
  ex.answers = {"red", "dark red"};
  ex.box.frame = 1;
  ex.box.centre_cam = Eigen::Vector3f(0.1f, -0.2f, 2.3456789f);
  ex.box.size_cam = Eigen::Vector3f(0.5f, 0.8f, 0.45f);
  if (i % 2 == 0) ex.target_map = noise_image(16, 16, 11 + i);
  ex.meta = {{"episode_id", "e" + std::to_string(i)}, {"low_actions", {2, 2}}};
  return ex;
}

bool same_image(const cv::Mat& a, const cv::Mat& b) {
  if (a.empty() || b.empty()) return a.empty() && b.empty();
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

void expect_same(const data::Example& a, const data::Example& b) {
  EXPECT_EQ(a.task, b.task);
  EXPECT_EQ(a.id, b.id);
  EXPECT_EQ(a.scene_id, b.scene_id);
  EXPECT_EQ(a.split, b.split);
  EXPECT_EQ(a.instruction, b.instruction);
  EXPECT_EQ(a.question, b.question);
  EXPECT_EQ(a.situation, b.situation);
  EXPECT_EQ(a.description, b.description);
  ASSERT_EQ(a.views.size(), b.views.size());
  for (std::size_t v = 0; v < a.views.size(); ++v) {
    EXPECT_TRUE(same_image(a.views[v].rgb, b.views[v].rgb)) << v;
    EXPECT_EQ(a.views[v].label, b.views[v].label);
    EXPECT_EQ(a.views[v].position_world, b.views[v].position_world);  // bit-exact floats
    EXPECT_EQ(a.views[v].yaw, b.views[v].yaw);
    EXPECT_EQ(a.view_poses[v].matrix(), b.view_poses[v].matrix());
  }
  EXPECT_TRUE(same_image(a.current, b.current));
  EXPECT_TRUE(same_image(a.map.rgb, b.map.rgb));
  EXPECT_EQ(a.map.variant, b.map.variant);
  EXPECT_EQ(a.map.drawn_labels, b.map.drawn_labels);
  EXPECT_EQ(a.action, b.action);
  EXPECT_EQ(a.answers, b.answers);
  EXPECT_EQ(a.box.frame, b.box.frame);
  EXPECT_EQ(a.box.centre_cam, b.box.centre_cam);
  EXPECT_EQ(a.box.size_cam, b.box.size_cam);
  EXPECT_TRUE(same_image(a.target_map, b.target_map));
  EXPECT_EQ(a.meta, b.meta);
}

fs::path temp_dir(const std::string& name) {
  fs::path d = fs::temp_directory_path() / ("insightmap_test_data_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

}  // namespace

TEST(DataShard, ExampleCodecIsExact) {
  for (int i = 0; i < 8; ++i) {
    const data::Example ex = make_example(i);
    expect_same(ex, data::decode_example(data::encode_example(ex)));
  }
}

TEST(DataShard, WriteReadRandomAccessAndStream) {
  const fs::path dir = temp_dir("rw");
  const std::string path = (dir / "a.imshard").string();
  {
    data::ShardWriter w(path);
    for (int i = 0; i < 13; ++i) w.append(make_example(i));
    EXPECT_FALSE(fs::exists(path)) << "shard visible before finish()";
    w.finish();
  }
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  data::ShardReader r(path);
  ASSERT_EQ(r.size(), 13u);
  for (int i : {12, 0, 5, 7, 3}) expect_same(make_example(i), r.read(i));  // out of order
  EXPECT_EQ(r.read_meta(4)["id"], "scene/x/4");
  EXPECT_THROW(r.read(13), std::out_of_range);
  std::size_t seen = 0;
  const std::size_t n = data::stream_shard(path, [&](const data::RawRecord& rec) {
    expect_same(make_example(static_cast<int>(seen)), data::decode_example(rec));
    ++seen;
  });
  EXPECT_EQ(n, 13u);
  fs::remove_all(dir);
}

TEST(DataShard, UnfinishedWriterLeavesNothing) {
  const fs::path dir = temp_dir("abort");
  const std::string path = (dir / "b.imshard").string();
  {
    data::ShardWriter w(path);
    w.append(make_example(1));
  }  // destroyed without finish(): e.g. an exception while generating
  EXPECT_FALSE(fs::exists(path));
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  fs::remove_all(dir);
}

TEST(DataShard, CorruptionAndTruncationAreReported) {
  const fs::path dir = temp_dir("corrupt");
  const std::string path = (dir / "c.imshard").string();
  {
    data::ShardWriter w(path);
    for (int i = 0; i < 3; ++i) w.append(make_example(i));
    w.finish();
  }
  std::uint64_t off = 0;
  {
    data::ShardReader r(path);
    off = data::kShardHeaderBytes + r.record_bytes(0) + r.record_bytes(1) / 2;  // inside record 1
  }
  {
    std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(static_cast<std::streamoff>(off));
    char c = 0;
    f.read(&c, 1);
    c = static_cast<char>(c ^ 0x5a);
    f.seekp(static_cast<std::streamoff>(off));
    f.write(&c, 1);
  }
  data::ShardReader r(path);
  EXPECT_NO_THROW(r.read(0));
  try {
    r.read(1);
    FAIL() << "corrupt record read without error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("record 1"), std::string::npos) << e.what();
  }
  // Truncated: the footer is gone.
  fs::resize_file(path, fs::file_size(path) - 5);
  EXPECT_THROW(data::ShardReader{path}, std::runtime_error);
  fs::remove_all(dir);
}

namespace {
std::vector<std::uint8_t> slurp_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<std::uint8_t>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}
void spit_bytes(const std::string& path, const std::vector<std::uint8_t>& b) {
  std::ofstream(path, std::ios::binary | std::ios::trunc).write(reinterpret_cast<const char*>(b.data()),
                                                                  static_cast<std::streamsize>(b.size()));
}
std::uint32_t le32(const std::uint8_t* p) { return p[0] | (p[1] << 8) | (p[2] << 16) | (std::uint32_t{p[3]} << 24); }
void put_le64(std::uint8_t* p, std::uint64_t v) {
  for (int k = 0; k < 8; ++k) p[k] = static_cast<std::uint8_t>(v >> (8 * k));
}
// The record crc (zlib's crc32), so a forged size reaches the size checks instead of the crc check.
std::uint32_t crc32_of(const std::uint8_t* p, std::size_t n) {
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return c ^ 0xFFFFFFFFu;
}
}  // namespace

// Issue 18: sizes read from a shard are untrusted. A count whose 16*count wraps, a blob size whose
// pos + n wraps, and a blob size of a terabyte are errors naming the value, never a wrapped
// bounds check, an out-of-range copy or a terabyte allocation.
TEST(DataShard, HostileSizesAreErrorsNotOverflows) {
  const fs::path dir = temp_dir("hostile");
  const std::string path = (dir / "h.imshard").string();
  {
    data::ShardWriter w(path);
    for (int i = 0; i < 2; ++i) w.append(make_example(i));
    w.finish();
  }
  const auto good = slurp_bytes(path);
  auto expect_runtime_error = [&](const std::function<void()>& f, const std::string& needle) {
    try {
      f();
      ADD_FAILURE() << "no error (wanted one naming '" << needle << "')";
    } catch (const std::runtime_error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << "not a runtime_error naming '" << needle << "': " << e.what();
    }
  };

  // count + 2^60 in header and footer: 16 * count wraps to the true index size.
  {
    auto b = good;
    const std::uint64_t count = 2 + (std::uint64_t{1} << 60);
    put_le64(b.data() + 16, count);
    put_le64(b.data() + b.size() - 24, count);
    spit_bytes(path, b);
    expect_runtime_error([&] { data::ShardReader r(path); }, std::to_string(count));
  }
  // Record 0's first blob size set so that pos + n wraps to 1 (crc recomputed).
  const std::size_t rec = data::kShardHeaderBytes;
  const std::uint32_t json_bytes = le32(good.data() + rec + 4), num_blobs = le32(good.data() + rec + 8);
  ASSERT_GT(num_blobs, 0u);
  const std::uint64_t pos = 16 + 8ull * num_blobs + json_bytes;
  std::uint64_t record_bytes = 0;
  {
    data::ShardReader r0((spit_bytes(path, good), path));
    record_bytes = r0.record_bytes(0);
  }
  auto with_blob0 = [&](std::uint64_t n) {
    auto b = good;
    put_le64(b.data() + rec + 16, n);
    const std::uint32_t crc = crc32_of(b.data() + rec + 16, static_cast<std::size_t>(record_bytes - 16));
    for (int k = 0; k < 4; ++k) b[rec + 12 + static_cast<std::size_t>(k)] = static_cast<std::uint8_t>(crc >> (8 * k));
    spit_bytes(path, b);
  };
  const std::uint64_t wrap = ~std::uint64_t{0} - pos + 2;  // pos + wrap == 1 (mod 2^64)
  with_blob0(wrap);
  {
    data::ShardReader r(path);
    expect_runtime_error([&] { r.read_raw(0); }, std::to_string(wrap));
  }
  // A terabyte blob: stream_shard must not allocate what the file cannot hold.
  const std::uint64_t tera = std::uint64_t{1} << 40;
  with_blob0(tera);
  expect_runtime_error([&] { data::stream_shard(path, [](const data::RawRecord&) {}); }, std::to_string(tera));
  // Sizes whose sum wraps (2^63 + 2^63): an overflow, named, not a small read.
  {
    auto b = good;
    ASSERT_GE(num_blobs, 2u);
    put_le64(b.data() + rec + 16, std::uint64_t{1} << 63);
    put_le64(b.data() + rec + 24, std::uint64_t{1} << 63);
    spit_bytes(path, b);
    expect_runtime_error([&] { data::stream_shard(path, [](const data::RawRecord&) {}); }, "overflow");
  }
  fs::remove_all(dir);
}

TEST(DataShard, CorpusDirectoryIndexesShardsAndShufflesDeterministically) {
  const fs::path dir = temp_dir("corpus");
  std::vector<data::ShardSummary> shards;
  int next = 0;
  for (int s = 0; s < 3; ++s) {
    data::ShardSummary sum;
    sum.file = "shard-0000" + std::to_string(s) + data::kShardSuffix;
    data::ShardWriter w((dir / sum.file).string());
    for (int k = 0; k < 4 + s; ++k, ++next) {
      const data::Example ex = make_example(next);
      w.append(ex);
      sum.task_index.push_back(data::task_code(ex.task));
    }
    w.finish();
    sum.count = w.count();
    shards.push_back(sum);
  }
  data::write_manifest(dir.string(), shards, {{"seed", 5}});
  data::Dataset ds(dir.string());
  ASSERT_EQ(ds.size(), static_cast<std::size_t>(next));
  for (int i = 0; i < next; ++i) EXPECT_EQ(ds.get_meta(i)["id"], "scene/x/" + std::to_string(i));
  expect_same(make_example(9), ds.get(9));
  const auto nav = ds.indices_of(tasks::TaskKind::navigation);
  for (auto i : nav) EXPECT_EQ(i % 4, 0u);
  EXPECT_EQ(ds.task_counts().at("nav"), nav.size());
  EXPECT_EQ(ds.manifest()["seed"], 5);
  const auto a = ds.shuffled_order(42), b = ds.shuffled_order(42), c = ds.shuffled_order(43);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  EXPECT_EQ(std::set<std::size_t>(a.begin(), a.end()).size(), ds.size());
  EXPECT_THROW(ds.get(ds.size()), std::out_of_range);
  // Manifest disagreeing with a shard is refused, naming the shard.
  shards[1].count += 1;
  shards[1].task_index.push_back('n');
  data::write_manifest(dir.string(), shards);
  try {
    data::Dataset bad(dir.string());
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("shard-00001"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}
