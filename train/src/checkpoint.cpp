#include "insightmap/train/checkpoint.hpp"

#include "insightmap/model/manifest.hpp"
#include "insightmap/model/safetensors.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>

namespace insightmap::train {
namespace fs = std::filesystem;
using nlohmann::json;

namespace {
constexpr const char* kStateFile = "trainer_state.json";
constexpr const char* kOptimFile = "optimizer.safetensors";

// fsync of a file or directory: a checkpoint that reached its final name is on disk, not only in
// the page cache, so a power cut cannot leave `latest` naming a directory of empty files.
void sync_path(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw CheckpointError("cannot open '" + path + "' to sync it: " + std::strerror(errno));
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) throw CheckpointError("cannot sync '" + path + "': " + std::strerror(err));
}

std::string parent_of(const std::string& path) {
  const fs::path p = fs::path(path).parent_path();
  return p.empty() ? "." : p.string();
}

void write_text_atomic(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw CheckpointError("cannot write '" + tmp + "'");
    out << text;
    out.flush();
    if (!out) throw CheckpointError("write failed: '" + tmp + "'");
  }
  sync_path(tmp);
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) throw CheckpointError("cannot rename '" + tmp + "' to '" + path + "': " + ec.message());
  sync_path(parent_of(path));
}
}  // namespace

void save_checkpoint(const std::string& dir, const TrainState& state, const std::vector<float>& exp_avg,
                     const std::vector<float>& exp_avg_sq, const std::function<void(const std::string&)>& write_files) {
  const fs::path target(dir);
  const std::string tmp = dir + ".tmp-" + std::to_string(::getpid());
  std::error_code ec;
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp, ec);
  if (ec) throw CheckpointError("cannot create '" + tmp + "': " + ec.message());
  try {
    write_files(tmp);
    const auto n = static_cast<int64_t>(exp_avg.size());
    model::write_safetensors(tmp + "/" + kOptimFile,
                             {model::NamedTensor{"exp_avg", {n}, exp_avg, {}, false},
                              model::NamedTensor{"exp_avg_sq", {n}, exp_avg_sq, {}, false}},
                             {{"optimizer_step", std::to_string(state.optimizer_step)}});
    json files = json::object();
    for (const auto& e : fs::directory_iterator(tmp)) {
      if (!e.is_regular_file()) continue;
      const std::string name = e.path().filename().string();
      if (name == kStateFile) continue;
      files[name] = {{"bytes", e.file_size()}, {"fnv1a64", model::fnv1a64_hex(model::file_fnv1a64(e.path().string()))}};
    }
    json j{{"format", "insightmap-train-state"},
           {"version", 1},
           {"stage", state.stage},
           {"stage_step", state.stage_step},
           {"global_step", state.global_step},
           {"optimizer_step", state.optimizer_step},
           {"stream", {{"position", state.stream.position}, {"taken", state.stream.taken}}},
           {"stages_done", state.stages_done},
           {"train_config", state.train_config},
           {"extra", state.extra},
           {"files", files}};
    write_text_atomic(tmp + "/" + kStateFile, j.dump(1) + "\n");
    for (const auto& e : fs::directory_iterator(tmp))
      if (e.is_regular_file()) sync_path(e.path().string());
    sync_path(tmp);
  } catch (const std::exception& e) {
    fs::remove_all(tmp, ec);
    throw CheckpointError("checkpoint '" + dir + "': " + e.what());
  }
  // Replace an existing directory: move it aside, move the new one in, drop the old one.
  const std::string old = dir + ".old-" + std::to_string(::getpid());
  if (fs::exists(target)) {
    fs::rename(target, old, ec);
    if (ec) throw CheckpointError("cannot move aside '" + dir + "': " + ec.message());
  }
  fs::rename(tmp, target, ec);
  if (ec) throw CheckpointError("cannot rename '" + tmp + "' to '" + dir + "': " + ec.message());
  sync_path(parent_of(dir));
  fs::remove_all(old, ec);
}

LoadedCheckpoint load_checkpoint(const std::string& dir) {
  const std::string where = "checkpoint '" + dir + "'";
  if (!fs::is_directory(dir)) throw CheckpointError(where + " is not a directory");
  const std::string state_path = dir + "/" + kStateFile;
  std::ifstream in(state_path);
  if (!in) throw CheckpointError(where + ": missing " + std::string(kStateFile) + " (not a training checkpoint)");
  json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw CheckpointError(where + ": " + kStateFile + " is corrupt: " + e.what());
  }
  LoadedCheckpoint out;
  try {
    if (j.at("format") != "insightmap-train-state")
      throw CheckpointError("format is " + j.at("format").dump() + ", expected \"insightmap-train-state\"");
    if (j.at("version") != 1) throw CheckpointError("version " + j.at("version").dump() + " is not supported (1)");
    // Every recorded file, the optimiser moments included, must be there and intact.
    try {
      model::verify_manifest(dir, {});
    } catch (const std::runtime_error& e) {
      throw CheckpointError(e.what());
    }
    auto& s = out.state;
    s.stage = j.at("stage").get<std::string>();
    s.stage_step = j.at("stage_step").get<int>();
    s.global_step = j.at("global_step").get<long>();
    s.optimizer_step = j.at("optimizer_step").get<int>();
    s.stream.position = j.at("stream").at("position").get<std::uint64_t>();
    s.stream.taken = j.at("stream").at("taken").get<std::map<std::string, std::uint64_t>>();
    s.stages_done = j.at("stages_done").get<std::vector<std::string>>();
    s.train_config = j.at("train_config");
    s.extra = j.value("extra", json::object());
    auto opt = model::SafetensorsFile::open(dir + "/" + kOptimFile);
    out.exp_avg = opt.f32("exp_avg");
    out.exp_avg_sq = opt.f32("exp_avg_sq");
  } catch (const CheckpointError& e) {
    throw CheckpointError(where + ": " + e.what());
  } catch (const std::exception& e) {
    throw CheckpointError(where + ": " + kStateFile + " or " + kOptimFile + " is malformed: " + e.what());
  }
  return out;
}

std::string latest_checkpoint(const std::string& output_dir) {
  std::ifstream in(output_dir + "/checkpoints/latest");
  if (!in) return "";
  std::string name;
  std::getline(in, name);
  if (name.empty()) return "";
  return output_dir + "/checkpoints/" + name;
}

void mark_latest(const std::string& output_dir, const std::string& dir, int keep) {
  const fs::path ckdir = fs::path(output_dir) / "checkpoints";
  write_text_atomic((ckdir / "latest").string(), fs::path(dir).filename().string() + "\n");
  // What another (killed) process's save left: its half-written copy (`<dir>.tmp-<pid>`, or the
  // file `latest.tmp.<pid>`), or the old copy it moved aside (`<dir>.old-<pid>`) once the new one is
  // in place. This process's own are never in flight here: mark_latest follows the save.
  const std::string pid = std::to_string(::getpid());
  std::vector<std::string> steps, stale;
  for (const auto& e : fs::directory_iterator(ckdir)) {
    const std::string n = e.path().filename().string();
    const auto tmp = n.find(e.is_directory() ? ".tmp-" : ".tmp."), old = e.is_directory() ? n.find(".old-") : std::string::npos;
    if (tmp != std::string::npos || old != std::string::npos) {
      const std::size_t at = tmp != std::string::npos ? tmp : old;
      const bool ours = n.compare(at + 5, std::string::npos, pid) == 0;
      const bool replaced = old != std::string::npos && fs::is_directory(ckdir / n.substr(0, old));
      if (!ours && (tmp != std::string::npos || replaced)) stale.push_back(n);
    } else if (e.is_directory() && n.rfind("step-", 0) == 0) {
      steps.push_back(n);
    }
  }
  std::error_code ec;
  for (const auto& n : stale) fs::remove_all(ckdir / n, ec);
  std::sort(steps.begin(), steps.end());
  const std::string keep_name = fs::path(dir).filename().string();
  const int excess = static_cast<int>(steps.size()) - keep;
  for (int i = 0; i < excess; ++i)
    if (steps[i] != keep_name) fs::remove_all(ckdir / steps[i], ec);
}

}  // namespace insightmap::train
