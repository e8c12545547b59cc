// Shard files (format in shard.hpp / docs/data.md): writer, random-access reader, stream reader,
// corpus directory, and the Example <-> record codec.
#include "insightmap/data/shard.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <zlib.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <stdexcept>

namespace insightmap::data {

namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

void put_u32(std::vector<std::uint8_t>& b, std::uint32_t v) {
  for (int i = 0; i < 4; ++i) b.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
void put_u64(std::vector<std::uint8_t>& b, std::uint64_t v) {
  for (int i = 0; i < 8; ++i) b.push_back(static_cast<std::uint8_t>(v >> (8 * i)));
}
std::uint32_t get_u32(const std::uint8_t* p) {
  std::uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= static_cast<std::uint32_t>(p[i]) << (8 * i);
  return v;
}
std::uint64_t get_u64(const std::uint8_t* p) {
  std::uint64_t v = 0;
  for (int i = 0; i < 8; ++i) v |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  return v;
}

std::string errno_text() { return std::strerror(errno); }

void write_all(int fd, const std::uint8_t* data, std::size_t n, const std::string& path) {
  while (n > 0) {
    const ssize_t w = ::write(fd, data, n);
    if (w < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error("cannot write " + path + ": " + errno_text());
    }
    data += w;
    n -= static_cast<std::size_t>(w);
  }
}

void pread_all(int fd, std::uint8_t* data, std::size_t n, std::uint64_t offset, const std::string& path) {
  while (n > 0) {
    const ssize_t r = ::pread(fd, data, n, static_cast<off_t>(offset));
    if (r < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error("cannot read " + path + ": " + errno_text());
    }
    if (r == 0) throw std::runtime_error(path + ": unexpected end of file at byte " + std::to_string(offset));
    data += r;
    n -= static_cast<std::size_t>(r);
    offset += static_cast<std::uint64_t>(r);
  }
}

// ---- image + geometry codec ----------------------------------------------------------------

std::vector<std::uint8_t> encode_png(const cv::Mat& rgb, int compression, const std::string& what) {
  if (rgb.type() != CV_8UC3) throw std::runtime_error(what + ": image is not CV_8UC3");
  cv::Mat bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);  // imencode takes BGR and writes R, G, B to the file
  std::vector<std::uint8_t> out;
  if (!cv::imencode(".png", bgr, out, {cv::IMWRITE_PNG_COMPRESSION, compression}))
    throw std::runtime_error(what + ": PNG encoding failed");
  return out;
}

cv::Mat decode_png(const std::vector<std::uint8_t>& bytes, const std::string& what) {
  cv::Mat bgr = cv::imdecode(bytes, cv::IMREAD_COLOR);
  if (bgr.empty()) throw std::runtime_error(what + ": PNG decoding failed");
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

json vec3(const Eigen::Vector3f& v) { return json::array({v.x(), v.y(), v.z()}); }
Eigen::Vector3f vec3_of(const json& j, const std::string& what) {
  if (!j.is_array() || j.size() != 3) throw std::runtime_error("record field " + what + " is not [x, y, z]");
  return {j[0].get<float>(), j[1].get<float>(), j[2].get<float>()};
}
json pose_json(const Eigen::Isometry3f& T) {  // 3x4 row-major [R | t]
  json a = json::array();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) a.push_back(T.matrix()(r, c));
  return a;
}
Eigen::Isometry3f pose_of(const json& j, const std::string& what) {
  if (!j.is_array() || j.size() != 12) throw std::runtime_error("record field " + what + " is not 12 numbers");
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 4; ++c) T.matrix()(r, c) = j[r * 4 + c].get<float>();
  return T;
}

// A record's id for an error message; "?" when it has none, or not as a string (m.value() would
// throw a json type_error from inside the handler that reports the first error).
std::string id_of(const json& m) {
  const auto it = m.find("id");
  return it != m.end() && it->is_string() ? it->get<std::string>() : "?";
}

const json& field(const json& j, const char* key) {
  auto it = j.find(key);
  if (it == j.end()) throw std::runtime_error(std::string("record has no field '") + key + "'");
  return *it;
}

}  // namespace

// ---- Example <-> RawRecord ---------------------------------------------------------------------

RawRecord encode_example(const Example& ex, int png_compression) {
  if (png_compression < 0 || png_compression > 9)
    throw std::invalid_argument("png_compression " + std::to_string(png_compression) + " is not in 0..9");
  if (ex.view_poses.size() != ex.views.size())
    throw std::invalid_argument("example '" + ex.id + "': " + std::to_string(ex.views.size()) + " views but " +
                                std::to_string(ex.view_poses.size()) + " view poses");
  RawRecord rec;
  json& m = rec.meta;
  json blobs = json::array();
  auto add_blob = [&](const std::string& name, const cv::Mat& img) {
    rec.blob_names.push_back(name);
    rec.blobs.push_back(encode_png(img, png_compression, "example '" + ex.id + "' image " + name));
    blobs.push_back({{"name", name}, {"format", "png"}, {"width", img.cols}, {"height", img.rows}});
  };
  m["task"] = tasks::task_name(ex.task);
  m["id"] = ex.id;
  m["scene_id"] = ex.scene_id;
  m["split"] = ex.split;
  m["instruction"] = ex.instruction;
  m["question"] = ex.question;
  m["situation"] = ex.situation;
  m["description"] = ex.description;
  json views = json::array();
  for (std::size_t i = 0; i < ex.views.size(); ++i) {
    const auto& v = ex.views[i];
    views.push_back({{"label", v.label},
                     {"position_world", vec3(v.position_world)},
                     {"yaw", v.yaw},
                     {"T_world_cam", pose_json(ex.view_poses[i])}});
    add_blob("view_" + std::to_string(i), v.rgb);
  }
  m["views"] = views;
  m["has_current"] = !ex.current.empty();
  if (!ex.current.empty()) add_blob("current", ex.current);
  m["map"] = {{"variant", tasks::map_variant_name(ex.map.variant)}, {"drawn_labels", ex.map.drawn_labels},
              {"present", !ex.map.rgb.empty()}};
  if (!ex.map.rgb.empty()) add_blob("map", ex.map.rgb);
  m["action"] = {{"type", static_cast<int>(ex.action.type)}, {"steps", ex.action.steps}};
  m["answers"] = ex.answers;
  m["box"] = {{"frame", ex.box.frame}, {"centre_cam", vec3(ex.box.centre_cam)}, {"size_cam", vec3(ex.box.size_cam)}};
  m["has_target_map"] = !ex.target_map.empty();
  if (!ex.target_map.empty()) add_blob("target_map", ex.target_map);
  m["meta"] = ex.meta;
  m["blobs"] = blobs;
  return rec;
}

Example decode_example(const RawRecord& rec) {
  const json& m = rec.meta;
  Example ex;
  try {
    auto blob = [&](const std::string& name) -> const std::vector<std::uint8_t>& {
      for (std::size_t i = 0; i < rec.blob_names.size(); ++i)
        if (rec.blob_names[i] == name) return rec.blobs[i];
      throw std::runtime_error("record has no blob '" + name + "'");
    };
    ex.task = tasks::parse_task(field(m, "task").get<std::string>());
    ex.id = field(m, "id").get<std::string>();
    ex.scene_id = field(m, "scene_id").get<std::string>();
    ex.split = field(m, "split").get<std::string>();
    ex.instruction = field(m, "instruction").get<std::string>();
    ex.question = field(m, "question").get<std::string>();
    ex.situation = field(m, "situation").get<std::string>();
    ex.description = field(m, "description").get<std::string>();
    const json& views = field(m, "views");
    for (std::size_t i = 0; i < views.size(); ++i) {
      const json& v = views[i];
      tasks::LabelledView lv;
      lv.label = field(v, "label").get<int>();
      lv.position_world = vec3_of(field(v, "position_world"), "views[" + std::to_string(i) + "].position_world");
      lv.yaw = field(v, "yaw").get<float>();
      lv.rgb = decode_png(blob("view_" + std::to_string(i)), "view_" + std::to_string(i));
      ex.views.push_back(std::move(lv));
      ex.view_poses.push_back(pose_of(field(v, "T_world_cam"), "views[" + std::to_string(i) + "].T_world_cam"));
    }
    if (field(m, "has_current").get<bool>()) ex.current = decode_png(blob("current"), "current");
    const json& map = field(m, "map");
    ex.map.variant = tasks::parse_map_variant(field(map, "variant").get<std::string>());
    ex.map.drawn_labels = field(map, "drawn_labels").get<std::vector<int>>();
    if (field(map, "present").get<bool>()) ex.map.rgb = decode_png(blob("map"), "map");
    const json& a = field(m, "action");
    const int type = field(a, "type").get<int>();
    if (type < 0 || type > 3) throw std::runtime_error("action type " + std::to_string(type) + " is not 0..3");
    ex.action.type = static_cast<tasks::Action>(type);
    ex.action.steps = field(a, "steps").get<int>();
    ex.answers = field(m, "answers").get<std::vector<std::string>>();
    const json& b = field(m, "box");
    ex.box.frame = field(b, "frame").get<int>();
    ex.box.centre_cam = vec3_of(field(b, "centre_cam"), "box.centre_cam");
    ex.box.size_cam = vec3_of(field(b, "size_cam"), "box.size_cam");
    if (field(m, "has_target_map").get<bool>()) ex.target_map = decode_png(blob("target_map"), "target_map");
    ex.meta = field(m, "meta");
  } catch (const json::exception& e) {
    throw std::runtime_error("malformed record '" + id_of(m) + "': " + e.what());
  } catch (const std::invalid_argument& e) {
    throw std::runtime_error("malformed record '" + id_of(m) + "': " + e.what());
  }
  return ex;
}

// ---- writer ------------------------------------------------------------------------------------

ShardWriter::ShardWriter(std::string path, ShardWriterOptions options)
    : path_(std::move(path)), tmp_(path_ + ".tmp"), options_(options) {
  if (options_.png_compression < 0 || options_.png_compression > 9)
    throw std::invalid_argument("png_compression " + std::to_string(options_.png_compression) + " is not in 0..9");
  fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) throw std::runtime_error("cannot create " + tmp_ + ": " + errno_text());
  std::vector<std::uint8_t> header(kShardHeaderBytes, 0);  // patched by finish()
  write_all(fd_, header.data(), header.size(), tmp_);
  pos_ = kShardHeaderBytes;
}

ShardWriter::~ShardWriter() {
  if (fd_ >= 0) ::close(fd_);
  if (!finished_) ::unlink(tmp_.c_str());
}

void ShardWriter::append(const Example& ex) { append(encode_example(ex, options_.png_compression)); }

void ShardWriter::append(const RawRecord& rec) {
  if (finished_) throw std::logic_error("ShardWriter::append after finish() on " + path_);
  if (rec.blobs.size() != rec.blob_names.size()) throw std::invalid_argument("record blob names/blobs differ in count");
  json meta = rec.meta;
  if (!meta.contains("blobs")) {
    json blobs = json::array();
    for (const auto& n : rec.blob_names) blobs.push_back({{"name", n}, {"format", "png"}});
    meta["blobs"] = blobs;
  }
  const std::string text = meta.dump();
  std::vector<std::uint8_t> body;  // everything after the crc field
  body.reserve(text.size() + 8 * rec.blobs.size());
  for (const auto& b : rec.blobs) put_u64(body, b.size());
  body.insert(body.end(), text.begin(), text.end());
  uLong crc = crc32(0L, Z_NULL, 0);
  crc = crc32(crc, body.data(), static_cast<uInt>(body.size()));
  for (const auto& b : rec.blobs) crc = crc32(crc, b.data(), static_cast<uInt>(b.size()));
  std::vector<std::uint8_t> head(kRecordMagic, kRecordMagic + 4);
  put_u32(head, static_cast<std::uint32_t>(text.size()));
  put_u32(head, static_cast<std::uint32_t>(rec.blobs.size()));
  put_u32(head, static_cast<std::uint32_t>(crc));
  const std::uint64_t start = pos_;
  write_all(fd_, head.data(), head.size(), tmp_);
  write_all(fd_, body.data(), body.size(), tmp_);
  std::uint64_t n = head.size() + body.size();
  for (const auto& b : rec.blobs) {
    write_all(fd_, b.data(), b.size(), tmp_);
    n += b.size();
  }
  pos_ += n;
  offsets_.emplace_back(start, n);
}

void ShardWriter::finish() {
  if (finished_) return;
  std::vector<std::uint8_t> tail;
  const std::uint64_t index_offset = pos_;
  for (const auto& [off, n] : offsets_) {
    put_u64(tail, off);
    put_u64(tail, n);
  }
  put_u64(tail, offsets_.size());
  put_u64(tail, index_offset);
  tail.insert(tail.end(), kShardEndMagic, kShardEndMagic + 8);
  write_all(fd_, tail.data(), tail.size(), tmp_);
  std::vector<std::uint8_t> header(kShardMagic, kShardMagic + 8);
  put_u32(header, kShardVersion);
  put_u32(header, 0);
  put_u64(header, offsets_.size());
  put_u64(header, index_offset);
  header.resize(kShardHeaderBytes, 0);
  if (::pwrite(fd_, header.data(), header.size(), 0) != static_cast<ssize_t>(header.size()))
    throw std::runtime_error("cannot write header of " + tmp_ + ": " + errno_text());
  if (::fsync(fd_) != 0) throw std::runtime_error("cannot sync " + tmp_ + ": " + errno_text());
  ::close(fd_);
  fd_ = -1;
  if (std::rename(tmp_.c_str(), path_.c_str()) != 0)
    throw std::runtime_error("cannot rename " + tmp_ + " to " + path_ + ": " + errno_text());
  finished_ = true;
}

// ---- reader ------------------------------------------------------------------------------------

namespace {

struct RecordHead {
  std::uint32_t json_bytes = 0, num_blobs = 0, crc = 0;
};

RecordHead parse_head(const std::uint8_t* p, const std::string& where) {
  if (std::memcmp(p, kRecordMagic, 4) != 0) throw std::runtime_error(where + ": bad record magic");
  return {get_u32(p + 4), get_u32(p + 8), get_u32(p + 12)};
}

// Parses one whole record (bytes from its magic) and checks its crc.
RawRecord parse_record(const std::vector<std::uint8_t>& bytes, const std::string& where) {
  if (bytes.size() < 16) throw std::runtime_error(where + ": record shorter than its header");
  const RecordHead h = parse_head(bytes.data(), where);
  const std::size_t sizes_end = 16 + 8 * static_cast<std::size_t>(h.num_blobs);
  if (bytes.size() < sizes_end + h.json_bytes) throw std::runtime_error(where + ": record truncated");
  const uLong crc = crc32(crc32(0L, Z_NULL, 0), bytes.data() + 16, static_cast<uInt>(bytes.size() - 16));
  if (static_cast<std::uint32_t>(crc) != h.crc) throw std::runtime_error(where + ": crc32 mismatch (corrupt record)");
  RawRecord rec;
  std::size_t pos = sizes_end + h.json_bytes;
  try {
    rec.meta = json::parse(bytes.begin() + static_cast<std::ptrdiff_t>(sizes_end),
                           bytes.begin() + static_cast<std::ptrdiff_t>(sizes_end + h.json_bytes));
  } catch (const json::exception& e) {
    throw std::runtime_error(where + ": bad JSON: " + e.what());
  }
  const json* names = rec.meta.contains("blobs") ? &rec.meta["blobs"] : nullptr;
  if (names && !names->is_array())
    throw std::runtime_error(where + ": field \"blobs\" is " + names->type_name() + ", not an array");
  for (std::uint32_t b = 0; b < h.num_blobs; ++b) {
    const std::uint64_t n = get_u64(bytes.data() + 16 + 8 * b);
    // n is untrusted: compare against what is left (pos <= size here), never pos + n (it wraps).
    if (n > bytes.size() - pos)
      throw std::runtime_error(where + ": blob " + std::to_string(b) + " declares " + std::to_string(n) +
                               " bytes; the record has " + std::to_string(bytes.size() - pos) + " left (truncated)");
    rec.blobs.emplace_back(bytes.begin() + static_cast<std::ptrdiff_t>(pos),
                           bytes.begin() + static_cast<std::ptrdiff_t>(pos + n));
    pos += n;
    std::string name = std::to_string(b);
    if (names && b < names->size()) {
      const json& entry = (*names)[b];
      if (!entry.is_object())
        throw std::runtime_error(where + ": blobs[" + std::to_string(b) + "] is " + entry.type_name() + ", not an object");
      if (entry.contains("name") && !entry["name"].is_string())
        throw std::runtime_error(where + ": blobs[" + std::to_string(b) + "].name is " + entry["name"].type_name() +
                                 ", not a string");
      name = entry.value("name", name);
    }
    rec.blob_names.push_back(std::move(name));
  }
  return rec;
}

}  // namespace

ShardReader::ShardReader(std::string path) : path_(std::move(path)) {
  fd_ = ::open(path_.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd_ < 0) throw std::runtime_error("cannot open shard " + path_ + ": " + errno_text());
  struct stat st {};
  if (::fstat(fd_, &st) != 0) throw std::runtime_error("cannot stat " + path_ + ": " + errno_text());
  const std::uint64_t size = static_cast<std::uint64_t>(st.st_size);
  if (size < kShardHeaderBytes + 24) {
    ::close(fd_);
    throw std::runtime_error(path_ + ": not a shard (" + std::to_string(size) + " bytes)");
  }
  try {
    std::vector<std::uint8_t> header(kShardHeaderBytes), footer(24);
    pread_all(fd_, header.data(), header.size(), 0, path_);
    pread_all(fd_, footer.data(), footer.size(), size - 24, path_);
    if (std::memcmp(header.data(), kShardMagic, 8) != 0) throw std::runtime_error(path_ + ": bad magic (not a shard)");
    const std::uint32_t version = get_u32(header.data() + 8);
    if (version != kShardVersion)
      throw std::runtime_error(path_ + ": shard version " + std::to_string(version) + " (this reader reads 1)");
    if (std::memcmp(footer.data() + 16, kShardEndMagic, 8) != 0)
      throw std::runtime_error(path_ + ": bad footer (truncated or unfinished shard)");
    const std::uint64_t count = get_u64(header.data() + 16), index_offset = get_u64(header.data() + 24);
    if (count != get_u64(footer.data()) || index_offset != get_u64(footer.data() + 8))
      throw std::runtime_error(path_ + ": header and footer disagree");
    // count and index_offset are untrusted: 16 * count and the sum may wrap, so check by division.
    if (index_offset < kShardHeaderBytes || index_offset > size - 24 || count > (size - 24 - index_offset) / 16 ||
        16 * count != size - 24 - index_offset)
      throw std::runtime_error(path_ + ": index of " + std::to_string(count) + " records at offset " +
                               std::to_string(index_offset) + " does not match the file size " + std::to_string(size));
    std::vector<std::uint8_t> idx(16 * count);
    if (count > 0) pread_all(fd_, idx.data(), idx.size(), index_offset, path_);
    index_.resize(count);
    for (std::uint64_t i = 0; i < count; ++i) {
      index_[i] = {get_u64(idx.data() + 16 * i), get_u64(idx.data() + 16 * i + 8)};
      if (index_[i].first < kShardHeaderBytes || index_[i].first > index_offset ||
          index_[i].second > index_offset - index_[i].first)
        throw std::runtime_error(path_ + ": index entry " + std::to_string(i) + " out of bounds");
    }
  } catch (...) {
    ::close(fd_);
    throw;
  }
}

ShardReader::~ShardReader() {
  if (fd_ >= 0) ::close(fd_);
}

RawRecord ShardReader::read_raw(std::size_t i) const {
  if (i >= index_.size())
    throw std::out_of_range(path_ + ": record " + std::to_string(i) + " >= count " + std::to_string(index_.size()));
  std::vector<std::uint8_t> bytes(index_[i].second);
  pread_all(fd_, bytes.data(), bytes.size(), index_[i].first, path_);
  return parse_record(bytes, path_ + " record " + std::to_string(i));
}

json ShardReader::read_meta(std::size_t i) const {
  if (i >= index_.size())
    throw std::out_of_range(path_ + ": record " + std::to_string(i) + " >= count " + std::to_string(index_.size()));
  const std::string where = path_ + " record " + std::to_string(i);
  std::uint8_t head[16];
  pread_all(fd_, head, 16, index_[i].first, path_);
  const RecordHead h = parse_head(head, where);
  const std::uint64_t start = index_[i].first + 16 + 8ull * h.num_blobs;
  if (16 + 8ull * h.num_blobs + h.json_bytes > index_[i].second) throw std::runtime_error(where + ": record truncated");
  std::string text(h.json_bytes, '\0');
  pread_all(fd_, reinterpret_cast<std::uint8_t*>(text.data()), text.size(), start, path_);
  try {
    return json::parse(text);
  } catch (const json::exception& e) {
    throw std::runtime_error(where + ": bad JSON: " + e.what());
  }
}

std::uint64_t ShardReader::record_bytes(std::size_t i) const { return index_.at(i).second; }

std::size_t stream_shard(const std::string& path, const std::function<void(const RawRecord&)>& fn) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open shard " + path);
  std::vector<std::uint8_t> header(kShardHeaderBytes);
  if (!in.read(reinterpret_cast<char*>(header.data()), kShardHeaderBytes) ||
      std::memcmp(header.data(), kShardMagic, 8) != 0)
    throw std::runtime_error(path + ": bad magic (not a shard)");
  // count is 0 in the header of a shard still being written: then read until the records end.
  const std::uint64_t count = get_u64(header.data() + 16);
  in.seekg(0, std::ios::end);
  const std::uint64_t file_size = static_cast<std::uint64_t>(in.tellg());
  in.seekg(static_cast<std::streamoff>(kShardHeaderBytes));
  std::size_t n = 0;
  while (count == 0 || n < count) {
    std::vector<std::uint8_t> bytes(16);
    if (!in.read(reinterpret_cast<char*>(bytes.data()), 16)) break;
    if (std::memcmp(bytes.data(), kRecordMagic, 4) != 0) break;  // index or garbage: records ended
    const RecordHead h = parse_head(bytes.data(), path);
    // num_blobs is untrusted too: its table of sizes must fit in the file before it is allocated.
    const std::uint64_t table_at = static_cast<std::uint64_t>(in.tellg());
    if (8ull * h.num_blobs > file_size - table_at) {
      if (count == 0) break;  // a shard still being written may end inside its last record
      throw std::runtime_error(path + " record " + std::to_string(n) + ": declares " + std::to_string(h.num_blobs) +
                               " blobs, whose sizes alone need " + std::to_string(8ull * h.num_blobs) +
                               " bytes; the file has " + std::to_string(file_size - table_at) + " left");
    }
    bytes.resize(16 + 8ull * h.num_blobs);
    if (!in.read(reinterpret_cast<char*>(bytes.data() + 16), 8ll * h.num_blobs)) break;
    // The sizes are untrusted: their sum may overflow, and it must fit in what the file still
    // holds before anything is allocated for it.
    std::uint64_t rest = h.json_bytes, largest = 0;
    std::uint32_t largest_at = 0;
    for (std::uint32_t b = 0; b < h.num_blobs; ++b) {
      const std::uint64_t blob = get_u64(bytes.data() + 16 + 8 * b);
      if (blob > largest) largest = blob, largest_at = b;
      if (__builtin_add_overflow(rest, blob, &rest))
        throw std::runtime_error(path + " record " + std::to_string(n) + ": blob sizes overflow 64 bits at blob " +
                                 std::to_string(b) + " (" + std::to_string(blob) + " bytes)");
    }
    const std::uint64_t here = static_cast<std::uint64_t>(in.tellg());
    if (rest > file_size - here) {
      // A shard still being written (count 0) may end inside its last record; a finished one may not.
      if (count == 0) break;
      throw std::runtime_error(path + " record " + std::to_string(n) + ": declares " + std::to_string(rest) +
                               " bytes of JSON and blobs (the largest, blob " + std::to_string(largest_at) + ", " +
                               std::to_string(largest) + "); the file has " + std::to_string(file_size - here) +
                               " left");
    }
    const std::size_t before = bytes.size();
    bytes.resize(before + rest);
    if (!in.read(reinterpret_cast<char*>(bytes.data() + before), static_cast<std::streamsize>(rest))) break;
    fn(parse_record(bytes, path + " record " + std::to_string(n)));
    ++n;
  }
  return n;
}

// ---- corpus directory --------------------------------------------------------------------------

std::vector<std::size_t> shuffled_indices(std::size_t n, std::uint64_t seed) {
  std::vector<std::size_t> p(n);
  for (std::size_t i = 0; i < n; ++i) p[i] = i;
  std::mt19937_64 rng(seed);
  for (std::size_t i = n; i > 1; --i) {
    // Unbiased j in [0, i): rejection on the raw 64-bit draw (std distributions differ by platform).
    const std::uint64_t bound = i, limit = UINT64_MAX - UINT64_MAX % bound;
    std::uint64_t r;
    do r = rng(); while (r >= limit);
    std::swap(p[i - 1], p[static_cast<std::size_t>(r % bound)]);
  }
  return p;
}

Dataset::Dataset(const std::string& dir) : dir_(dir) {
  const fs::path mpath = fs::path(dir) / kManifestName;
  std::ifstream in(mpath);
  if (!in) throw std::runtime_error("corpus " + dir + ": no " + kManifestName);
  try {
    manifest_ = json::parse(in);
  } catch (const json::exception& e) {
    throw std::runtime_error(mpath.string() + ": bad JSON: " + e.what());
  }
  if (manifest_.value("format", std::string()) != "insightmap-corpus")
    throw std::runtime_error(mpath.string() + ": \"format\" is not \"insightmap-corpus\"");
  if (!manifest_.contains("shards") || !manifest_["shards"].is_array())
    throw std::runtime_error(mpath.string() + ": no \"shards\" array");
  for (const json& s : manifest_["shards"]) {
    const std::string file = s.value("file", std::string());
    auto reader = std::make_unique<ShardReader>((fs::path(dir) / file).string());
    const std::size_t count = s.value("count", std::size_t{0});
    if (reader->size() != count)
      throw std::runtime_error(mpath.string() + ": shard " + file + " holds " + std::to_string(reader->size()) +
                               " records, manifest says " + std::to_string(count));
    const std::string tasks_index = s.value("task_index", std::string());
    if (tasks_index.size() != count)
      throw std::runtime_error(mpath.string() + ": shard " + file + " task_index has " +
                               std::to_string(tasks_index.size()) + " entries, expected " + std::to_string(count));
    std::vector<std::uint8_t> kinds(count);
    for (std::size_t i = 0; i < count; ++i) {
      switch (tasks_index[i]) {
        case 'n': kinds[i] = static_cast<std::uint8_t>(tasks::TaskKind::navigation); break;
        case 'q': kinds[i] = static_cast<std::uint8_t>(tasks::TaskKind::qa); break;
        case 's': kinds[i] = static_cast<std::uint8_t>(tasks::TaskKind::situated_qa); break;
        case 'g': kinds[i] = static_cast<std::uint8_t>(tasks::TaskKind::grounding); break;
        default:
          throw std::runtime_error(mpath.string() + ": shard " + file + " task_index has '" +
                                   std::string(1, tasks_index[i]) + "'; known: n, q, s, g");
      }
    }
    starts_.push_back(total_);
    total_ += count;
    task_of_.push_back(std::move(kinds));
    shards_.push_back(std::move(reader));
  }
}

std::pair<std::size_t, std::size_t> Dataset::locate(std::size_t i) const {
  if (i >= total_)
    throw std::out_of_range("corpus " + dir_ + ": index " + std::to_string(i) + " >= size " + std::to_string(total_));
  const auto it = std::upper_bound(starts_.begin(), starts_.end(), i);
  const std::size_t s = static_cast<std::size_t>(it - starts_.begin()) - 1;
  return {s, i - starts_[s]};
}

Example Dataset::get(std::size_t i) const {
  const auto [s, k] = locate(i);
  return shards_[s]->read(k);
}
RawRecord Dataset::get_raw(std::size_t i) const {
  const auto [s, k] = locate(i);
  return shards_[s]->read_raw(k);
}
json Dataset::get_meta(std::size_t i) const {
  const auto [s, k] = locate(i);
  return shards_[s]->read_meta(k);
}

char task_code(tasks::TaskKind task) {
  switch (task) {
    case tasks::TaskKind::navigation: return 'n';
    case tasks::TaskKind::qa: return 'q';
    case tasks::TaskKind::situated_qa: return 's';
    case tasks::TaskKind::grounding: return 'g';
  }
  return '?';
}

void write_manifest(const std::string& dir, const std::vector<ShardSummary>& shards, const json& extra) {
  json m = extra.is_object() ? extra : json::object();
  m["format"] = "insightmap-corpus";
  m["version"] = 1;
  json list = json::array();
  std::size_t total = 0;
  std::map<std::string, std::size_t> counts;
  for (auto t : {tasks::TaskKind::navigation, tasks::TaskKind::qa, tasks::TaskKind::situated_qa,
                 tasks::TaskKind::grounding})
    counts[tasks::task_name(t)] = 0;
  for (const auto& s : shards) {
    if (s.task_index.size() != s.count)
      throw std::invalid_argument("shard " + s.file + ": task_index length differs from count");
    list.push_back({{"file", s.file}, {"count", s.count}, {"task_index", s.task_index}});
    total += s.count;
    for (char c : s.task_index)
      for (auto& [name, n] : counts)
        if (task_code(tasks::parse_task(name)) == c) ++n;
  }
  m["shards"] = list;
  m["count"] = total;
  m["task_counts"] = counts;
  const fs::path path = fs::path(dir) / kManifestName, tmp = fs::path(dir) / (std::string(kManifestName) + ".tmp");
  {
    std::ofstream out(tmp);
    if (!out) throw std::runtime_error("cannot write " + tmp.string());
    out << m.dump(1) << "\n";
    if (!out) throw std::runtime_error("cannot write " + tmp.string());
  }
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) throw std::runtime_error("cannot rename " + tmp.string() + " to " + path.string() + ": " + ec.message());
}

std::vector<std::size_t> Dataset::shuffled_order(std::uint64_t seed) const { return shuffled_indices(total_, seed); }

std::vector<std::size_t> Dataset::indices_of(tasks::TaskKind task) const {
  std::vector<std::size_t> out;
  for (std::size_t s = 0; s < shards_.size(); ++s)
    for (std::size_t k = 0; k < task_of_[s].size(); ++k)
      if (task_of_[s][k] == static_cast<std::uint8_t>(task)) out.push_back(starts_[s] + k);
  return out;
}

std::map<std::string, std::size_t> Dataset::task_counts() const {
  std::map<std::string, std::size_t> c;
  for (auto t : {tasks::TaskKind::navigation, tasks::TaskKind::qa, tasks::TaskKind::situated_qa,
                 tasks::TaskKind::grounding})
    c[tasks::task_name(t)] = indices_of(t).size();
  return c;
}

}  // namespace insightmap::data
