// What the fuzz targets share. Each fuzz_<name>.cpp defines LLVMFuzzerTestOneInput over one parser
// of untrusted bytes; it is linked either with libFuzzer (scripts/run-fuzz) or with replay_main.cpp
// (the default build's unit test that replays the corpus and the saved crash inputs).
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <stdexcept>
#include <string>
#include <string_view>

#include <unistd.h>

namespace insightmap::fuzz {

// For parsers that only read a path: the input written to a file of its own in the temp
// directory, "insightmap-fuzz-<target>-<pid><suffix>", rewritten for every input and removed when
// the process exits normally (libFuzzer's exit and the replay main both run static destructors).
// The pid keeps parallel runs (ctest -j, libFuzzer -jobs) apart.
class TempFile {
 public:
  explicit TempFile(std::string target) : target_(std::move(target)) {}
  ~TempFile() {
    std::error_code ec;
    for (const auto& p : written_) std::filesystem::remove(p, ec);
  }
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;

  // Writes data[0, size) to the file for `suffix` (".ply", ".json.gz" ...) and returns its path.
  // A failed write is the harness's fault, not the parser's: it throws std::logic_error, which no
  // target catches, so it cannot pass silently.
  std::string write(const uint8_t* data, size_t size, const std::string& suffix = "") {
    const std::string path = (std::filesystem::temp_directory_path() /
                              ("insightmap-fuzz-" + target_ + "-" + std::to_string(::getpid()) + suffix))
                                 .string();
    written_.insert(path);
    std::FILE* f = std::fopen(path.c_str(), "wb");
    const bool ok = f && (size == 0 || std::fwrite(data, 1, size, f) == size);
    if (f && std::fclose(f) != 0) throw std::logic_error("fuzz harness: cannot close " + path);
    if (!ok) throw std::logic_error("fuzz harness: cannot write " + path);
    return path;
  }

 private:
  std::string target_;
  std::set<std::string> written_;
};

// A property the parser promises did not hold: print what and abort, which libFuzzer reports as a
// crash (and saves the input) and which fails the replay test.
[[noreturn]] inline void property_failed(const std::string& what) {
  std::fprintf(stderr, "fuzz property violated: %s\n", what.c_str());
  std::abort();
}

inline std::string_view as_text(const uint8_t* data, size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

// The suffix the public-format readers decide by: ".json.gz" when the bytes start with gzip's
// magic (1f 8b), so the corpus exercises the inflating path too, else ".json".
inline std::string json_suffix(const uint8_t* data, size_t size) {
  return size >= 2 && data[0] == 0x1f && data[1] == 0x8b ? ".json.gz" : ".json";
}

}  // namespace insightmap::fuzz
