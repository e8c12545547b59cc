#include "insightmap/model/safetensors.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

namespace insightmap::model {

std::string shape_str(const Shape& s) {
  std::ostringstream os;
  os << "[";
  for (size_t i = 0; i < s.size(); ++i) os << (i ? ", " : "") << s[i];
  os << "]";
  return os.str();
}

std::string dtype_name(DType d) {
  switch (d) {
    case DType::F32: return "F32";
    case DType::F16: return "F16";
    case DType::BF16: return "BF16";
    case DType::I64: return "I64";
    case DType::I32: return "I32";
  }
  return "?";
}

namespace {

size_t elem_size(DType d) {
  switch (d) {
    case DType::F32: case DType::I32: return 4;
    case DType::F16: case DType::BF16: return 2;
    case DType::I64: return 8;
  }
  return 0;
}

bool parse_dtype(const std::string& s, DType& d) {
  if (s == "F32") d = DType::F32;
  else if (s == "F16") d = DType::F16;
  else if (s == "BF16") d = DType::BF16;
  else if (s == "I64") d = DType::I64;
  else if (s == "I32") d = DType::I32;
  else return false;
  return true;
}

float half_to_float(uint16_t h) {
  const uint32_t sign = (h & 0x8000u) << 16;
  uint32_t exp = (h >> 10) & 0x1f, mant = h & 0x3ffu, bits;
  if (exp == 0) {
    if (mant == 0) {
      bits = sign;
    } else {  // subnormal: renormalise
      exp = 127 - 15 + 1;
      while (!(mant & 0x400u)) { mant <<= 1; --exp; }
      mant &= 0x3ffu;
      bits = sign | (exp << 23) | (mant << 13);
    }
  } else if (exp == 31) {
    bits = sign | 0x7f800000u | (mant << 13);
  } else {
    bits = sign | ((exp + 127 - 15) << 23) | (mant << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

}  // namespace

SafetensorsFile::SafetensorsFile(SafetensorsFile&& o) noexcept { *this = std::move(o); }
SafetensorsFile& SafetensorsFile::operator=(SafetensorsFile&& o) noexcept {
  if (this != &o) {
    if (map_) munmap(map_, size_);
    path_ = std::move(o.path_);
    map_ = o.map_;
    size_ = o.size_;
    index_ = std::move(o.index_);
    metadata_ = std::move(o.metadata_);
    o.map_ = nullptr;
    o.size_ = 0;
  }
  return *this;
}
SafetensorsFile::~SafetensorsFile() {
  if (map_) munmap(map_, size_);
}

SafetensorsFile SafetensorsFile::open(const std::string& path) {
  auto fail = [&](const std::string& why) { return SafetensorsError("safetensors '" + path + "': " + why); };
  int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) throw fail(std::string("cannot open: ") + std::strerror(errno));
  struct stat st {};
  if (fstat(fd, &st) != 0) {
    ::close(fd);
    throw fail("cannot stat");
  }
  SafetensorsFile f;
  f.path_ = path;
  f.size_ = static_cast<size_t>(st.st_size);
  if (f.size_ < 8) {
    ::close(fd);
    throw fail("file is " + std::to_string(f.size_) + " bytes, shorter than the 8-byte header length");
  }
  f.map_ = mmap(nullptr, f.size_, PROT_READ, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (f.map_ == MAP_FAILED) {
    f.map_ = nullptr;
    throw fail("mmap failed");
  }
  const auto* base = static_cast<const uint8_t*>(f.map_);
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | base[i];
  if (n > f.size_ - 8) throw fail("header length " + std::to_string(n) + " runs past the end of the file");
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(reinterpret_cast<const char*>(base + 8), reinterpret_cast<const char*>(base + 8 + n));
  } catch (const std::exception& e) {
    throw fail(std::string("header is not valid JSON: ") + e.what());
  }
  if (!header.is_object()) throw fail("header is not a JSON object");
  const size_t data_start = 8 + n, data_size = f.size_ - data_start;
  std::vector<std::pair<size_t, size_t>> ranges;
  for (auto& [name, v] : header.items()) {
    if (name == "__metadata__") {
      if (v.is_object())
        for (auto& [k, s] : v.items())
          if (s.is_string()) f.metadata_[k] = s.get<std::string>();
      continue;
    }
    // Captured through an init-capture: clang before 16 cannot capture a structured binding.
    auto tfail = [&, &tensor = name](const std::string& why) { return fail("tensor '" + tensor + "': " + why); };
    if (!v.is_object() || !v.contains("dtype") || !v.contains("shape") || !v.contains("data_offsets"))
      throw tfail("entry needs dtype, shape and data_offsets");
    TensorInfo info;
    info.name = name;
    if (!v["dtype"].is_string() || !parse_dtype(v["dtype"].get<std::string>(), info.dtype))
      throw tfail("unsupported dtype " + v["dtype"].dump() + "; supported: F32, F16, BF16, I64, I32");
    if (!v["shape"].is_array()) throw tfail("shape is not an array");
    for (auto& d : v["shape"]) {
      if (!d.is_number_integer() || d.get<int64_t>() < 0) throw tfail("bad dimension " + d.dump());
      info.shape.push_back(d.get<int64_t>());
    }
    auto& off = v["data_offsets"];
    if (!off.is_array() || off.size() != 2 || !off[0].is_number_unsigned() || !off[1].is_number_unsigned())
      throw tfail("data_offsets must be two non-negative integers");
    const size_t b = off[0].get<size_t>(), e = off[1].get<size_t>();
    if (e < b || e > data_size)
      throw tfail("data_offsets [" + std::to_string(b) + ", " + std::to_string(e) + "] outside the " +
                  std::to_string(data_size) + "-byte data section");
    int64_t count = 0;
    try {
      count = numel(info.shape);
    } catch (const std::exception& ex) {
      throw tfail(ex.what());
    }
    size_t want = 0;
    if (__builtin_mul_overflow(static_cast<size_t>(count), elem_size(info.dtype), &want))
      throw tfail("shape " + shape_str(info.shape) + " of " + dtype_name(info.dtype) + ": byte count overflows 64 bits");
    // Every tensor starts at a multiple of its element size in the file (the data section starts
    // 8-aligned in files that pad their header, as every writer does), so mapped reads are aligned.
    if ((data_start + b) % elem_size(info.dtype) != 0)
      throw tfail("data_offsets start " + std::to_string(b) + " (file byte " + std::to_string(data_start + b) +
                  ") is not aligned to its " + std::to_string(elem_size(info.dtype)) + "-byte " +
                  dtype_name(info.dtype) + " elements");
    if (e - b != want)
      throw tfail("holds " + std::to_string(e - b) + " bytes but shape " + shape_str(info.shape) + " of " +
                  dtype_name(info.dtype) + " needs " + std::to_string(want));
    info.offset = data_start + b;
    info.bytes = e - b;
    ranges.push_back({b, e});
    f.index_[name] = info;
  }
  std::sort(ranges.begin(), ranges.end());
  for (size_t i = 1; i < ranges.size(); ++i)
    if (ranges[i].first < ranges[i - 1].second) throw fail("tensor data ranges overlap");
  return f;
}

const TensorInfo& SafetensorsFile::info(const std::string& name) const {
  auto it = index_.find(name);
  if (it == index_.end()) throw SafetensorsError("safetensors '" + path_ + "' has no tensor '" + name + "'");
  return it->second;
}

std::vector<std::string> SafetensorsFile::names() const {
  std::vector<std::string> out;
  for (auto& [k, v] : index_) out.push_back(k);
  return out;
}

void SafetensorsFile::read_f32(const std::string& name, float* out, const Shape& expected) const {
  const auto& t = info(name);
  if (!expected.empty() && expected != t.shape)
    throw SafetensorsError("safetensors '" + path_ + "': tensor '" + name + "' has shape " + shape_str(t.shape) +
                           ", expected " + shape_str(expected));
  const auto* p = static_cast<const uint8_t*>(map_) + t.offset;
  const size_t n = static_cast<size_t>(numel(t.shape));
  switch (t.dtype) {
    // An empty tensor (a 0 in its shape) copies nothing, and `out` may then be null (memcpy's UB).
    case DType::F32: if (n) std::memcpy(out, p, n * 4); break;
    case DType::F16:
      for (size_t i = 0; i < n; ++i) {
        uint16_t h;
        std::memcpy(&h, p + 2 * i, 2);
        out[i] = half_to_float(h);
      }
      break;
    case DType::BF16:
      for (size_t i = 0; i < n; ++i) {
        uint16_t h;
        std::memcpy(&h, p + 2 * i, 2);
        const uint32_t bits = static_cast<uint32_t>(h) << 16;
        std::memcpy(&out[i], &bits, 4);
      }
      break;
    default:
      throw SafetensorsError("safetensors '" + path_ + "': tensor '" + name + "' is " + dtype_name(t.dtype) +
                             ", not a float type");
  }
}

std::vector<float> SafetensorsFile::f32(const std::string& name) const {
  std::vector<float> out(static_cast<size_t>(numel(info(name).shape)));
  read_f32(name, out.data(), {});
  return out;
}

Mat SafetensorsFile::mat(const std::string& name) const {
  const auto& t = info(name);
  if (t.shape.size() > 2 || t.shape.empty())
    throw SafetensorsError("safetensors '" + path_ + "': tensor '" + name + "' has shape " + shape_str(t.shape) +
                           ", not 1-D or 2-D");
  const int64_t rows = t.shape.size() == 2 ? t.shape[0] : 1, cols = t.shape.back();
  Mat m(rows, cols);
  read_f32(name, m.data(), {});
  return m;
}

std::vector<int64_t> SafetensorsFile::i64(const std::string& name) const {
  const auto& t = info(name);
  const auto* p = static_cast<const uint8_t*>(map_) + t.offset;
  const size_t n = static_cast<size_t>(numel(t.shape));
  std::vector<int64_t> out(n);
  if (t.dtype == DType::I64) {
    if (n) std::memcpy(out.data(), p, n * 8);  // empty: out.data() may be null
  } else if (t.dtype == DType::I32) {
    for (size_t i = 0; i < n; ++i) {
      int32_t v;
      std::memcpy(&v, p + 4 * i, 4);
      out[i] = v;
    }
  } else {
    throw SafetensorsError("safetensors '" + path_ + "': tensor '" + name + "' is " + dtype_name(t.dtype) +
                           ", not an integer type");
  }
  return out;
}

void write_safetensors(const std::string& path, const std::vector<NamedTensor>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  nlohmann::json header = nlohmann::json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  // Integer tensors first, so every tensor starts at a multiple of its element size.
  std::vector<const NamedTensor*> order;
  for (auto& t : tensors) if (t.is_int) order.push_back(&t);
  for (auto& t : tensors) if (!t.is_int) order.push_back(&t);
  size_t off = 0;
  for (auto* t : order) {
    const size_t n = static_cast<size_t>(numel(t->shape));
    const size_t have = t->is_int ? t->i64.size() : t->f32.size();
    if (have != n)
      throw SafetensorsError("write '" + path + "': tensor '" + t->name + "' has " + std::to_string(have) +
                             " values but shape " + shape_str(t->shape));
    const size_t bytes = n * (t->is_int ? 8 : 4);
    header[t->name] = {{"dtype", t->is_int ? "I64" : "F32"}, {"shape", t->shape}, {"data_offsets", {off, off + bytes}}};
    off += bytes;
  }
  std::string h = header.dump();
  while ((h.size() % 8) != 0) h.push_back(' ');
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw SafetensorsError("write '" + path + "': cannot create " + tmp);
    uint64_t n = h.size();
    uint8_t len[8];
    for (int i = 0; i < 8; ++i) len[i] = static_cast<uint8_t>((n >> (8 * i)) & 0xff);
    out.write(reinterpret_cast<const char*>(len), 8);
    out.write(h.data(), static_cast<std::streamsize>(h.size()));
    for (auto* t : order) {
      if (t->is_int) out.write(reinterpret_cast<const char*>(t->i64.data()), static_cast<std::streamsize>(t->i64.size() * 8));
      else out.write(reinterpret_cast<const char*>(t->f32.data()), static_cast<std::streamsize>(t->f32.size() * 4));
    }
    out.flush();
    if (!out) {
      std::filesystem::remove(tmp);
      throw SafetensorsError("write '" + path + "': I/O error while writing " + tmp);
    }
  }
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) {
    std::filesystem::remove(tmp);
    throw SafetensorsError("write '" + path + "': rename failed: " + ec.message());
  }
}

}  // namespace insightmap::model
