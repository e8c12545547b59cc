// Fuzz target: the shard reader (data/shard.hpp): ShardReader's open (header, footer, index) and
// read_raw / read_meta / decode_example of every record, and stream_shard's index-free walk, which
// training reads every corpus through.
//
// Each record carries a crc32; a fuzzer cannot compute one, so it would never get past that check.
// A hostile file can, so every input is read twice: as given, and with the crc of every record
// whose bounds fit (found through the index and through the walk from byte 64) rewritten, so that
// mutations reach the JSON and blob parsing behind the check.
//
// std::runtime_error (and std::out_of_range, std::invalid_argument) naming the file and record are
// the documented failures; anything else is a finding.
#include "fuzz_util.hpp"

#include "insightmap/data/shard.hpp"

#include <zlib.h>

#include <cstring>
#include <vector>

namespace {

std::uint64_t u64_at(const std::vector<uint8_t>& b, std::size_t at) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | b[at + static_cast<std::size_t>(i)];
  return v;
}
std::uint32_t u32_at(const std::vector<uint8_t>& b, std::size_t at) {
  return static_cast<std::uint32_t>(b[at]) | (static_cast<std::uint32_t>(b[at + 1]) << 8) |
         (static_cast<std::uint32_t>(b[at + 2]) << 16) | (static_cast<std::uint32_t>(b[at + 3]) << 24);
}

// Writes the crc32 of bytes [start + 16, start + len) at start + 12 (docs/data.md's record layout).
void set_crc(std::vector<uint8_t>& b, std::uint64_t start, std::uint64_t len) {
  if (len < 16 || start > b.size() || len > b.size() - start) return;
  const uLong crc = crc32(crc32(0L, Z_NULL, 0), b.data() + start + 16, static_cast<uInt>(len - 16));
  for (int i = 0; i < 4; ++i) b[start + 12 + static_cast<std::size_t>(i)] = static_cast<uint8_t>(crc >> (8 * i));
}

void fix_crcs(std::vector<uint8_t>& b) {
  const std::size_t size = b.size();
  if (size < insightmap::data::kShardHeaderBytes + 24) return;
  // Through the index named by the footer (count, index_offset, magic).
  const std::uint64_t count = u64_at(b, size - 24), index_offset = u64_at(b, size - 16);
  if (index_offset <= size - 24 && count <= (size - 24 - index_offset) / 16)
    for (std::uint64_t i = 0; i < count; ++i)
      set_crc(b, u64_at(b, index_offset + 16 * i), u64_at(b, index_offset + 16 * i + 8));
  // Through the walk from byte 64: magic, u32 json bytes, u32 blobs, crc, u64 blob sizes, JSON, blobs.
  std::uint64_t pos = insightmap::data::kShardHeaderBytes;
  while (pos + 16 <= size && std::memcmp(b.data() + pos, insightmap::data::kRecordMagic, 4) == 0) {
    const std::uint64_t json_bytes = u32_at(b, pos + 4), blobs = u32_at(b, pos + 8);
    std::uint64_t len = 16 + 8 * blobs + json_bytes;
    if (len > size - pos) return;
    for (std::uint64_t k = 0; k < blobs; ++k) {
      const std::uint64_t n = u64_at(b, pos + 16 + 8 * k);
      if (n > size - pos - len) return;
      len += n;
    }
    set_crc(b, pos, len);
    pos += len;
  }
}

void read_everything(const std::string& path) {
  namespace data = insightmap::data;
  try {
    const data::ShardReader reader(path);
    for (std::size_t i = 0; i < reader.size(); ++i) {
      try {
        (void)reader.read_meta(i);
        (void)data::decode_example(reader.read_raw(i));
      } catch (const std::runtime_error&) {
      }
    }
  } catch (const std::runtime_error&) {
  }
  try {
    (void)data::stream_shard(path, [](const data::RawRecord& rec) {
      try {
        (void)data::decode_example(rec);
      } catch (const std::runtime_error&) {
      }
    });
  } catch (const std::runtime_error&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static insightmap::fuzz::TempFile file("shard");
  read_everything(file.write(data, size, ".imshard"));
  std::vector<uint8_t> fixed(data, data + size);
  fix_crcs(fixed);
  if (size && std::memcmp(fixed.data(), data, size) != 0) read_everything(file.write(fixed.data(), fixed.size(), ".imshard"));
  return 0;
}
