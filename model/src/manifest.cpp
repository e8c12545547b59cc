#include "insightmap/model/manifest.hpp"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace insightmap::model {

namespace fs = std::filesystem;

std::uint64_t file_fnv1a64(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read '" + path + "'");
  std::uint64_t h = 1469598103934665603ULL;
  std::vector<char> buf(1 << 16);
  while (in) {
    in.read(buf.data(), static_cast<std::streamsize>(buf.size()));
    const auto n = in.gcount();
    for (std::streamsize i = 0; i < n; ++i) h = (h ^ static_cast<unsigned char>(buf[i])) * 1099511628211ULL;
  }
  if (in.bad()) throw std::runtime_error("read error in '" + path + "'");
  return h;
}

std::string fnv1a64_hex(std::uint64_t h) {
  std::ostringstream hex;
  hex << std::hex << h;
  return hex.str();
}

bool verify_manifest(const std::string& dir, const std::vector<std::string>& may_be_absent) {
  const fs::path state = fs::path(dir) / "trainer_state.json";
  if (!fs::is_regular_file(state)) return false;
  nlohmann::json j;
  {
    std::ifstream in(state);
    try {
      in >> j;
    } catch (const std::exception& e) {
      throw std::runtime_error("trainer_state.json is corrupt: " + std::string(e.what()));
    }
  }
  if (!j.is_object() || !j.contains("files") || !j["files"].is_object())
    throw std::runtime_error("trainer_state.json has no \"files\" manifest");
  for (auto it = j["files"].begin(); it != j["files"].end(); ++it) {
    const std::string& name = it.key();
    if (name.empty() || name.find('/') != std::string::npos || name == "." || name == "..")
      throw std::runtime_error("trainer_state.json names the file '" + name + "', which is not a file of the checkpoint");
    const nlohmann::json& e = it.value();
    if (!e.is_object() || !e.contains("bytes") || !e["bytes"].is_number_unsigned() || !e.contains("fnv1a64") ||
        !e["fnv1a64"].is_string())
      throw std::runtime_error("trainer_state.json: the entry of " + name + " is malformed: " + e.dump());
    const fs::path path = fs::path(dir) / name;
    if (!fs::exists(path)) {
      if (std::find(may_be_absent.begin(), may_be_absent.end(), name) != may_be_absent.end()) continue;
      throw std::runtime_error("missing file " + name);
    }
    const auto bytes = fs::file_size(path);
    if (bytes != e["bytes"].get<std::uintmax_t>())
      throw std::runtime_error(name + " has " + std::to_string(bytes) + " bytes, the checkpoint recorded " +
                               e["bytes"].dump() + " (truncated or replaced)");
    const std::string got = fnv1a64_hex(file_fnv1a64(path.string()));
    if (got != e["fnv1a64"].get<std::string>())
      throw std::runtime_error(name + " fails its checksum (fnv1a64 " + got + ", recorded " +
                               e["fnv1a64"].get<std::string>() + "): the file is corrupt");
  }
  return true;
}

}  // namespace insightmap::model
