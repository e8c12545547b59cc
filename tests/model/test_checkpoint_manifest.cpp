// The checkpoint manifest (model/manifest.hpp): Bagel::load refuses a trained checkpoint whose files
// do not match trainer_state.json, naming the file, so insightmapd never serves (or reloads into) a
// truncated or corrupted model. Runs on a copy of the shipped checkpoint.
#include "insightmap/model/bagel.hpp"
#include "insightmap/model/manifest.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <unistd.h>

namespace fs = std::filesystem;
namespace im = insightmap::model;

namespace {

const fs::path kShipped = fs::path(INSIGHTMAP_SOURCE_DIR) / "models" / "insightmap-tiny";

class Manifest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("insightmap-manifest-" + std::to_string(::getpid()) + "-" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    for (const auto& e : fs::directory_iterator(kShipped))
      if (e.is_regular_file()) fs::copy_file(e.path(), dir_ / e.path().filename());
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string load_error() {
    try {
      (void)im::Bagel::load(dir_.string());
    } catch (const std::runtime_error& e) {
      return e.what();
    }
    return "";
  }
  fs::path dir_;
};

}  // namespace

TEST_F(Manifest, TheShippedCheckpointMatchesItsManifestAndLoads) {
  ASSERT_TRUE(fs::is_regular_file(dir_ / "trainer_state.json"));
  EXPECT_TRUE(im::verify_manifest(dir_.string(), {"optimizer.safetensors"}));
  EXPECT_EQ(load_error(), "");
}

TEST_F(Manifest, AFlippedByteInTheWeightsIsRefusedByName) {
  const fs::path w = dir_ / "model.safetensors";
  std::fstream f(w, std::ios::in | std::ios::out | std::ios::binary);
  f.seekg(static_cast<std::streamoff>(fs::file_size(w) / 2));
  char c = 0;
  f.read(&c, 1);
  f.seekp(static_cast<std::streamoff>(fs::file_size(w) / 2));
  c = static_cast<char>(c ^ 0x01);
  f.write(&c, 1);
  f.close();
  const std::string e = load_error();
  EXPECT_NE(e.find("model.safetensors fails its checksum"), std::string::npos) << e;
  EXPECT_NE(e.find(dir_.string()), std::string::npos) << e;
}

TEST_F(Manifest, ATruncatedOrMissingFileIsRefusedByName) {
  fs::resize_file(dir_ / "ae.safetensors", 1000);
  std::string e = load_error();
  EXPECT_NE(e.find("ae.safetensors has 1000 bytes"), std::string::npos) << e;
  fs::copy_file(kShipped / "ae.safetensors", dir_ / "ae.safetensors", fs::copy_options::overwrite_existing);
  fs::remove(dir_ / "tokenizer.json");
  e = load_error();
  EXPECT_NE(e.find("missing file tokenizer.json"), std::string::npos) << e;
}

TEST_F(Manifest, OnlyTheOptimiserMayBeAbsentAndExtraFilesAreIgnored) {
  // The shipped checkpoint records optimizer.safetensors but does not ship it; a training resume
  // (which needs the moments) passes no exemption and is refused.
  EXPECT_FALSE(fs::exists(dir_ / "optimizer.safetensors"));
  try {
    im::verify_manifest(dir_.string(), {});
    FAIL() << "a missing optimizer.safetensors passed without exemption";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("missing file optimizer.safetensors"), std::string::npos) << e.what();
  }
  std::ofstream(dir_ / "NOTES.md") << "not in the manifest\n";
  EXPECT_TRUE(im::verify_manifest(dir_.string(), {"optimizer.safetensors"}));
}

TEST_F(Manifest, AMalformedManifestIsNamedAndADirectoryWithoutOneIsNotChecked) {
  std::ofstream(dir_ / "trainer_state.json") << R"({"files": {"../etc/passwd": {"bytes": 1, "fnv1a64": "0"}}})";
  std::string e = load_error();
  EXPECT_NE(e.find("'../etc/passwd', which is not a file of the checkpoint"), std::string::npos) << e;
  std::ofstream(dir_ / "trainer_state.json") << "{ not json";
  e = load_error();
  EXPECT_NE(e.find("trainer_state.json is corrupt"), std::string::npos) << e;
  fs::remove(dir_ / "trainer_state.json");
  EXPECT_FALSE(im::verify_manifest(dir_.string(), {}));
  EXPECT_EQ(load_error(), "");
}
