#pragma once
// The file manifest of a training checkpoint: trainer_state.json's "files": {name: {"bytes": n,
// "fnv1a64": "hex"}}, written by insightmap-train for every file of the checkpoint directory.
// Loading a checkpoint (training resume, insightmapd start-up and REQ_RELOAD, evaluation) checks
// it first, so a truncated, corrupted or swapped weight file is refused with an error naming it
// instead of being served.
#include <cstdint>
#include <string>
#include <vector>

namespace insightmap::model {

// FNV-1a 64 over a file's bytes. Throws std::runtime_error naming the file if it cannot be read.
std::uint64_t file_fnv1a64(const std::string& path);
// Lower-case hex without leading zeros, as the manifest records it.
std::string fnv1a64_hex(std::uint64_t h);

// Checks every file the manifest of `dir`/trainer_state.json records: present, of the recorded
// size, with the recorded hash. Names in `may_be_absent` may be missing (a served checkpoint ships
// no optimizer.safetensors) but are checked when present. Returns false, checking nothing, when
// `dir` has no trainer_state.json (a hand-made or converted checkpoint); true when checked.
// Throws std::runtime_error "<name> ..." naming the file (missing, "has N bytes, the checkpoint
// recorded M", "fails its checksum") or the malformed manifest.
bool verify_manifest(const std::string& dir, const std::vector<std::string>& may_be_absent);

}  // namespace insightmap::model
