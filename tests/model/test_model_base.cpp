// safetensors reader/writer, parameter arena and config parsing against the BAGEL fixture files.
#include "insightmap/model/config.hpp"
#include "insightmap/model/param_store.hpp"
#include "insightmap/model/safetensors.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

using namespace insightmap::model;

namespace {
const std::string kFixtures = std::string(INSIGHTMAP_TEST_DATA) + "/bagel-tiny";
std::string tmp_path(const std::string& name) {
  return (std::filesystem::temp_directory_path() / ("insightmap_test_" + std::to_string(::getpid()) + "_" + name)).string();
}
}  // namespace

TEST(Safetensors, ReadsFixtureHeaderShapesAndValues) {
  auto f = SafetensorsFile::open(kFixtures + "/model.safetensors");
  EXPECT_EQ(f.names().size(), 111u);  // README section 4.1: 111 tensors
  const auto& emb = f.info("language_model.model.embed_tokens.weight");
  EXPECT_EQ(emb.shape, (Shape{300, 64}));
  EXPECT_EQ(emb.dtype, DType::F32);
  auto m = f.mat("language_model.model.layers.0.self_attn.q_norm.weight");
  EXPECT_EQ(m.cols(), 16);
  // Norm weights were set to 1 + N(0, 0.1): all positive, mean near 1.
  EXPECT_NEAR(m.mean(), 1.0f, 0.15f);
  auto train = SafetensorsFile::open(kFixtures + "/train.safetensors");
  auto ids = train.i64("packed_text_ids");
  ASSERT_EQ(ids.size(), 19u);
  EXPECT_EQ(ids[0], 296);  // <|im_start|>
  EXPECT_THROW(f.info("no.such.tensor"), SafetensorsError);
}

TEST(Safetensors, WriterRoundTripsAndIsReadableBack) {
  const auto path = tmp_path("rt.safetensors");
  NamedTensor a{"a", {2, 3}, {1, 2, 3, 4, 5, -6.5f}, {}, false};
  NamedTensor b{"b", {4}, {}, {7, -8, 9, 10}, true};
  write_safetensors(path, {a, b}, {{"format", "pt"}});
  auto f = SafetensorsFile::open(path);
  EXPECT_EQ(f.f32("a"), a.f32);
  EXPECT_EQ(f.i64("b"), b.i64);
  EXPECT_EQ(f.metadata().at("format"), "pt");
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp." + std::to_string(::getpid())));
  std::filesystem::remove(path);
}

TEST(Safetensors, CorruptFilesGiveNamedErrors) {
  const auto path = tmp_path("bad.safetensors");
  auto write_raw = [&](const std::string& bytes) {
    std::ofstream(path, std::ios::binary) << bytes;
  };
  write_raw("abc");
  EXPECT_THROW(SafetensorsFile::open(path), SafetensorsError);
  // Header length far past the end of the file.
  write_raw(std::string("\xff\xff\x00\x00\x00\x00\x00\x00", 8) + "{}");
  EXPECT_THROW(SafetensorsFile::open(path), SafetensorsError);
  // Size mismatch: shape [2] of F32 needs 8 bytes, offsets give 4.
  std::string h = R"({"x":{"dtype":"F32","shape":[2],"data_offsets":[0,4]}})";
  while (h.size() % 8) h += ' ';
  std::string len(8, '\0');
  len[0] = static_cast<char>(h.size());
  write_raw(len + h + std::string(4, '\0'));
  try {
    SafetensorsFile::open(path);
    FAIL() << "expected an error";
  } catch (const SafetensorsError& e) {
    EXPECT_NE(std::string(e.what()).find("'x'"), std::string::npos) << e.what();
  }
  std::filesystem::remove(path);
}

// Issue 18: a header is untrusted. Misaligned offsets (documented as rejected) and shapes whose
// element count overflows are named errors.
TEST(Safetensors, MisalignedOffsetsAndOverflowingShapesAreRejected) {
  const auto path = tmp_path("hostile.safetensors");
  auto write_with = [&](const std::string& header_json, std::size_t data_bytes) {
    std::string h = header_json;
    while (h.size() % 8) h += ' ';
    std::string len(8, '\0');
    len[0] = static_cast<char>(h.size() & 0xff);
    len[1] = static_cast<char>(h.size() >> 8);
    std::ofstream(path, std::ios::binary) << len + h + std::string(data_bytes, '\0');
  };
  auto error_of = [&]() -> std::string {
    try {
      SafetensorsFile::open(path);
    } catch (const SafetensorsError& e) {
      return e.what();
    }
    return "<no error>";
  };
  // An F32 tensor at byte 2 of the data section.
  write_with(R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},"x":{"dtype":"F32","shape":[1],"data_offsets":[6,10]}})", 12);
  auto e = error_of();
  EXPECT_NE(e.find("'x'"), std::string::npos) << e;
  EXPECT_NE(e.find("not aligned"), std::string::npos) << e;
  // The same at an aligned offset opens.
  write_with(R"({"x":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})", 8);
  EXPECT_NO_THROW(SafetensorsFile::open(path));
  // 2^62 x 4 elements: numel wraps to 0 (and the byte count with it).
  write_with(R"({"y":{"dtype":"F32","shape":[4611686018427387904,4],"data_offsets":[0,0]}})", 0);
  e = error_of();
  EXPECT_NE(e.find("'y'"), std::string::npos) << e;
  EXPECT_NE(e.find("overflow"), std::string::npos) << e;
  std::filesystem::remove(path);
}

TEST(TensorShape, NumelRejectsOverflowAndNegativeDimensions) {
  EXPECT_EQ(numel({2, 3, 4}), 24);
  EXPECT_EQ(numel({}), 1);
  EXPECT_THROW(numel({int64_t{1} << 32, int64_t{1} << 32}), std::overflow_error);
  EXPECT_THROW(numel({3, -1}), std::invalid_argument);
}

TEST(Safetensors, Bf16AndF16WidenExactly) {
  const auto path = tmp_path("half.safetensors");
  // BF16 0x3FC0 = 1.5, F16 0x3E00 = 1.5, F16 0xC000 = -2, F16 0x0001 = 2^-24 (subnormal).
  std::string h = R"({"b":{"dtype":"BF16","shape":[1],"data_offsets":[0,2]},"h":{"dtype":"F16","shape":[3],"data_offsets":[2,8]}})";
  while (h.size() % 8) h += ' ';
  std::string len(8, '\0');
  len[0] = static_cast<char>(h.size());
  const unsigned char data[8] = {0xC0, 0x3F, 0x00, 0x3E, 0x00, 0xC0, 0x01, 0x00};
  std::ofstream(path, std::ios::binary) << len << h << std::string(reinterpret_cast<const char*>(data), 8);
  auto f = SafetensorsFile::open(path);
  EXPECT_EQ(f.f32("b")[0], 1.5f);
  auto hv = f.f32("h");
  EXPECT_EQ(hv[0], 1.5f);
  EXPECT_EQ(hv[1], -2.0f);
  EXPECT_EQ(hv[2], std::ldexp(1.0f, -24));
  std::filesystem::remove(path);
}

TEST(ParamStore, LoadsByNameAndRejectsShapeMismatch) {
  auto f = SafetensorsFile::open(kFixtures + "/model.safetensors");
  ParamStore ok;
  auto id = ok.declare("connector.fc1.weight", {64, 32});
  ok.finalize();
  EXPECT_EQ(ok.load(f), 1);
  EXPECT_EQ(ok.mat(id)(3, 5), f.mat("connector.fc1.weight")(3, 5));
  ParamStore bad;
  bad.declare("connector.fc1.weight", {32, 64});
  bad.finalize();
  EXPECT_THROW(bad.load(f), SafetensorsError);
  ParamStore missing;
  missing.declare("connector.fc3.weight", {1});
  missing.finalize();
  EXPECT_THROW(missing.load(f), SafetensorsError);
  EXPECT_EQ(missing.load(f, /*strict=*/false), 0);
}

TEST(Config, ParsesFixtureConfigAndDerivedValues) {
  auto c = BagelConfig::load(kFixtures + "/config.json");
  EXPECT_EQ(c.llm.hidden_size, 64);
  EXPECT_EQ(c.llm.head_dim(), 16);
  EXPECT_EQ(c.llm.kv_groups(), 2);
  EXPECT_EQ(c.vae.downsample(), 2);
  EXPECT_EQ(c.latent_downsample(), 4);
  EXPECT_EQ(c.patch_latent_dim(), 16);
  EXPECT_EQ(c.tokens.eos, 297);
  auto back = BagelConfig::from_json(c.to_json());
  EXPECT_EQ(back.llm.intermediate_size, c.llm.intermediate_size);
  auto j = c.to_json();
  j["llm_config"]["num_attention_heads"] = 5;
  try {
    BagelConfig::from_json(j);
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("num_attention_heads"), std::string::npos);
  }
}
