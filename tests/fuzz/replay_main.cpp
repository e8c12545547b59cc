// Replays fuzz inputs through LLVMFuzzerTestOneInput without libFuzzer, so the default (GCC) build
// runs every target's seed corpus and its saved crash inputs as an ordinary unit test.
//
//   fuzz_<target> CORPUS_DIR [CRASHES_DIR ...]
//
// CORPUS_DIR must exist and hold at least one input: a replay of nothing would pass on nothing.
// Every further directory must exist and may be empty (crashes/<target>/ before any finding).
// Hidden files (.gitkeep) are not inputs. Exit 0 when every input returned; an input that crashes
// or throws what the target does not expect takes the process down, after its "replay:" line.
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

namespace {

namespace fs = std::filesystem;

// The regular, non-hidden files of `dir`, sorted (a stable order makes a failure reproducible).
std::vector<fs::path> inputs_of(const fs::path& dir) {
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.is_regular_file() && e.path().filename().string().rfind('.', 0) != 0) files.push_back(e.path());
  std::sort(files.begin(), files.end());
  return files;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s CORPUS_DIR [CRASHES_DIR ...]\n", argv[0]);
    return 2;
  }
  std::size_t replayed = 0;
  for (int a = 1; a < argc; ++a) {
    const fs::path dir = argv[a];
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) {
      std::fprintf(stderr, "replay: '%s' is not a directory\n", dir.c_str());
      return 1;
    }
    const auto files = inputs_of(dir);
    if (a == 1 && files.empty()) {
      std::fprintf(stderr, "replay: corpus '%s' holds no inputs; a target needs at least one seed\n", dir.c_str());
      return 1;
    }
    for (const auto& f : files) {
      std::ifstream in(f, std::ios::binary);
      if (!in) {
        std::fprintf(stderr, "replay: cannot read '%s'\n", f.c_str());
        return 1;
      }
      const std::vector<char> bytes{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
      std::fprintf(stderr, "replay: %s (%zu bytes)\n", f.c_str(), bytes.size());
      std::fflush(stderr);
      // A copy of exactly `size` bytes on the heap, as libFuzzer passes it, so an over-read is an
      // over-read under a sanitizer here too.
      // An empty input still gets a valid pointer, as from libFuzzer.
      std::vector<uint8_t> input(bytes.begin(), bytes.end());
      static uint8_t empty = 0;
      LLVMFuzzerTestOneInput(input.empty() ? &empty : input.data(), input.size());
      ++replayed;
    }
  }
  std::fprintf(stderr, "replay: %zu inputs, all returned\n", replayed);
  return 0;
}
