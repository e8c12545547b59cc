// Tokenizer: tokenizer.json I/O (HF schema), encode (added tokens -> NFC -> Qwen2 split ->
// byte-level BPE) and decode.
#include "insightmap/model/tokenizer.hpp"
#include "tokenizer_internal.hpp"

#include <nlohmann/json.hpp>
#include <unicode/normalizer2.h>
#include <unicode/unistr.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <limits>
#include <sstream>
#include <unistd.h>

namespace insightmap::model {
namespace {

using json = nlohmann::json;
using ojson = nlohmann::ordered_json;

// The Qwen2 split pattern exactly as Qwen2's tokenizer.json spells it.
constexpr const char* kQwen2Pattern =
    R"re((?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}| ?[^\s\p{L}\p{N}]+[\r\n]*|\s*[\r\n]+|\s+(?!\S)|\s+)re";

uint64_t pair_key(int32_t a, int32_t b) {
  return (static_cast<uint64_t>(static_cast<uint32_t>(a)) << 32) | static_cast<uint32_t>(b);
}

// Field access with errors that name the field path.
struct Reader {
  std::string origin;
  [[noreturn]] void fail(const std::string& field, const std::string& why) const {
    throw TokenizerError(origin + ": " + field + ": " + why);
  }
  const json& get(const json& obj, const char* key, const std::string& path) const {
    auto it = obj.find(key);
    if (it == obj.end()) fail(path + key, "missing");
    return *it;
  }
  std::string str(const json& v, const std::string& path) const {
    if (!v.is_string()) fail(path, "expected a string, got " + v.dump());
    return v.get<std::string>();
  }
  int32_t id(const json& v, const std::string& path) const {
    if (!v.is_number_integer() || v.get<int64_t>() < 0 ||
        v.get<int64_t>() > std::numeric_limits<int32_t>::max()) {
      fail(path, "expected a non-negative 32-bit integer id, got " + v.dump());
    }
    return static_cast<int32_t>(v.get<int64_t>());
  }
  // `{"type": ..., "add_prefix_space": false, "use_regex": false}` as Qwen2 writes it.
  void byte_level(const json& v, const std::string& path) const {
    if (!v.is_object()) fail(path, "expected an object");
    const std::string type = str(get(v, "type", path + "."), path + ".type");
    if (type != "ByteLevel") fail(path + ".type", "'" + type + "' is not supported; expected 'ByteLevel'");
    if (v.value("add_prefix_space", false)) fail(path + ".add_prefix_space", "true is not supported");
    if (v.value("use_regex", true)) {
      fail(path + ".use_regex", "true (the GPT-2 split) is not supported; only the Qwen2 Split is");
    }
  }
};

}  // namespace

const std::vector<std::string>& default_special_tokens() {
  static const std::vector<std::string> tokens = {"<|endoftext|>", "<|im_start|>", "<|im_end|>",
                                                  "<|vision_start|>", "<|vision_end|>"};
  return tokens;
}

namespace detail {
std::string nfc_normalize(std::string_view text) {
  UErrorCode status = U_ZERO_ERROR;
  const icu::Normalizer2* nfc = icu::Normalizer2::getNFCInstance(status);
  if (U_FAILURE(status)) throw TokenizerError(std::string("ICU NFC unavailable: ") + u_errorName(status));
  const icu::UnicodeString in = icu::UnicodeString::fromUTF8(
      icu::StringPiece(text.data(), static_cast<int32_t>(text.size())));
  const icu::UnicodeString out = nfc->normalize(in, status);
  if (U_FAILURE(status)) throw TokenizerError(std::string("NFC normalisation failed: ") + u_errorName(status));
  std::string result;
  out.toUTF8String(result);
  return result;
}
}  // namespace detail

Tokenizer::Tokenizer(std::unordered_map<std::string, int32_t> vocab,
                     std::vector<std::pair<std::string, std::string>> merges,
                     std::vector<AddedToken> added, bool nfc)
    : vocab_(std::move(vocab)), merges_(std::move(merges)), added_(std::move(added)), nfc_(nfc) {
  int64_t size = 0;
  for (const auto& [tok, id] : vocab_) size = std::max<int64_t>(size, int64_t{id} + 1);
  for (const auto& a : added_) size = std::max<int64_t>(size, int64_t{a.id} + 1);
  // The ids are untrusted: dense ids 0..size-1 need at least `size` distinct tokens, so a larger
  // id than that is an error here, before anything is sized by it (one id of 2^31-1 would
  // otherwise allocate ~80 GB of tables).
  const int64_t tokens = static_cast<int64_t>(vocab_.size() + added_.size());
  if (size > tokens) {
    int64_t largest = -1;
    std::string where;
    for (const auto& [tok, id] : vocab_)
      if (id > largest) largest = id, where = "token '" + tok + "'";
    for (size_t k = 0; k < added_.size(); ++k)
      if (added_[k].id > largest) largest = added_[k].id, where = "added_tokens[" + std::to_string(k) + "]";
    throw TokenizerError("model.vocab: ids must be dense, 0.." + std::to_string(tokens - 1) + " for " +
                         std::to_string(tokens) + " tokens, but " + where + " has id " + std::to_string(largest));
  }
  id_to_token_.assign(static_cast<size_t>(size), std::string());
  std::vector<int8_t> used(static_cast<size_t>(size), 0);  // 1 vocab, 2 added, 3 both
  id_bytes_.assign(static_cast<size_t>(size), std::string());
  for (const auto& [tok, id] : vocab_) {
    if (id < 0) throw TokenizerError("model.vocab: token '" + tok + "' has negative id " + std::to_string(id));
    if (used[id]) {
      throw TokenizerError("model.vocab: id " + std::to_string(id) + " is used by both '" +
                           id_to_token_[id] + "' and '" + tok + "'");
    }
    used[id] = 1;
    id_to_token_[id] = tok;
    try {
      id_bytes_[id] = unicode_string_to_bytes(tok);
    } catch (const TokenizerError& e) {
      throw TokenizerError("model.vocab: token id " + std::to_string(id) + ": " + e.what());
    }
  }
  special_.assign(static_cast<size_t>(size), 0);
  for (size_t k = 0; k < added_.size(); ++k) {
    const AddedToken& a = added_[k];
    const std::string field = "added_tokens[" + std::to_string(k) + "]";
    if (a.id < 0) throw TokenizerError(field + ".id: negative id " + std::to_string(a.id));
    if (a.content.empty()) throw TokenizerError(field + ".content: empty");
    if (used[a.id] & 2) throw TokenizerError(field + ".id: id " + std::to_string(a.id) + " is already an added token");
    if ((used[a.id] & 1) && id_to_token_[a.id] != a.content) {
      throw TokenizerError(field + ".id: id " + std::to_string(a.id) + " is the vocab token '" +
                           id_to_token_[a.id] + "', not '" + a.content + "'");
    }
    used[a.id] |= 2;
    id_to_token_[a.id] = a.content;
    special_[a.id] = a.special ? 1 : 0;
  }
  for (int64_t id = 0; id < size; ++id) {
    if (!used[id]) throw TokenizerError("model.vocab: id " + std::to_string(id) + " is missing (ids must be dense)");
  }
  for (int b = 0; b < 256; ++b) {
    std::string ch;
    detail::append_utf8(ch, byte_to_unicode(static_cast<uint8_t>(b)));
    auto it = vocab_.find(ch);
    if (it == vocab_.end()) {
      throw TokenizerError("model.vocab: the byte-level character '" + ch + "' (byte " +
                           std::to_string(b) + ") is missing");
    }
    byte_id_[b] = it->second;
  }
  merge_rank_.reserve(merges_.size());
  for (size_t r = 0; r < merges_.size(); ++r) {
    const auto& [a, b] = merges_[r];
    const std::string field = "model.merges[" + std::to_string(r) + "]";
    auto ia = vocab_.find(a), ib = vocab_.find(b), iab = vocab_.find(a + b);
    if (ia == vocab_.end()) throw TokenizerError(field + ": token '" + a + "' is not in model.vocab");
    if (ib == vocab_.end()) throw TokenizerError(field + ": token '" + b + "' is not in model.vocab");
    if (iab == vocab_.end()) throw TokenizerError(field + ": merged token '" + a + b + "' is not in model.vocab");
    // A repeated pair keeps its first (lowest) rank, as HF does.
    merge_rank_.try_emplace(pair_key(ia->second, ib->second), static_cast<int32_t>(r), iab->second);
  }
}

namespace {
Tokenizer parse_tokenizer_json(std::string_view json_text, const std::string& origin);
}  // namespace

Tokenizer Tokenizer::load(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw TokenizerError("cannot open tokenizer file '" + path + "'");
  std::stringstream ss;
  ss << in.rdbuf();
  return from_json_text(ss.str(), path);
}

Tokenizer Tokenizer::from_json_text(std::string_view json_text, const std::string& origin) {
  try {
    return parse_tokenizer_json(json_text, origin);
  } catch (const json::exception& e) {
    // A field of the wrong JSON type deep inside (e.g. "use_regex": "yes").
    throw TokenizerError(origin + ": malformed tokenizer.json: " + e.what());
  }
}

namespace {
Tokenizer parse_tokenizer_json(std::string_view json_text, const std::string& origin) {
  Reader r{origin};
  json root;
  try {
    root = json::parse(json_text);
  } catch (const json::parse_error& e) {
    throw TokenizerError(origin + ": not valid JSON: " + e.what());
  }
  if (!root.is_object()) r.fail("(root)", "expected an object");
  const json& model = r.get(root, "model", "");
  if (!model.is_object()) r.fail("model", "expected an object");
  const std::string type = r.str(r.get(model, "type", "model."), "model.type");
  if (type != "BPE") r.fail("model.type", "'" + type + "' is not supported; expected 'BPE'");
  if (model.contains("dropout") && !model["dropout"].is_null() &&
      !(model["dropout"].is_number() && model["dropout"].get<double>() == 0.0)) {
    r.fail("model.dropout", "BPE dropout " + model["dropout"].dump() + " is not supported (use null)");
  }
  for (const char* key : {"continuing_subword_prefix", "end_of_word_suffix"}) {
    if (model.contains(key) && !model[key].is_null() && model[key] != "") {
      r.fail(std::string("model.") + key, model[key].dump() + " is not supported (byte-level BPE uses \"\")");
    }
  }

  const json& jv = r.get(model, "vocab", "model.");
  if (!jv.is_object()) r.fail("model.vocab", "expected an object token -> id");
  std::unordered_map<std::string, int32_t> vocab;
  vocab.reserve(jv.size());
  for (auto it = jv.begin(); it != jv.end(); ++it) {
    vocab.emplace(it.key(), r.id(it.value(), "model.vocab['" + it.key() + "']"));
  }

  const json& jm = r.get(model, "merges", "model.");
  if (!jm.is_array()) r.fail("model.merges", "expected an array");
  std::vector<std::pair<std::string, std::string>> merges;
  merges.reserve(jm.size());
  for (size_t k = 0; k < jm.size(); ++k) {
    const std::string field = "model.merges[" + std::to_string(k) + "]";
    const json& m = jm[k];
    if (m.is_string()) {
      const std::string s = m.get<std::string>();
      const size_t sp = s.find(' ');
      if (sp == std::string::npos || sp == 0 || sp + 1 == s.size() || s.find(' ', sp + 1) != std::string::npos) {
        r.fail(field, "'" + s + "' is not of the form \"left right\"");
      }
      merges.emplace_back(s.substr(0, sp), s.substr(sp + 1));
    } else if (m.is_array() && m.size() == 2 && m[0].is_string() && m[1].is_string()) {
      merges.emplace_back(m[0].get<std::string>(), m[1].get<std::string>());
    } else {
      r.fail(field, "expected \"left right\" or [left, right], got " + m.dump());
    }
  }

  std::vector<AddedToken> added;
  if (root.contains("added_tokens") && !root["added_tokens"].is_null()) {
    const json& ja = root["added_tokens"];
    if (!ja.is_array()) r.fail("added_tokens", "expected an array");
    for (size_t k = 0; k < ja.size(); ++k) {
      const std::string field = "added_tokens[" + std::to_string(k) + "]";
      if (!ja[k].is_object()) r.fail(field, "expected an object");
      AddedToken a;
      a.id = r.id(r.get(ja[k], "id", field + "."), field + ".id");
      a.content = r.str(r.get(ja[k], "content", field + "."), field + ".content");
      if (a.content.empty()) r.fail(field + ".content", "empty");
      if (ja[k].contains("special")) {
        if (!ja[k]["special"].is_boolean()) r.fail(field + ".special", "expected true or false");
        a.special = ja[k]["special"].get<bool>();
      } else {
        a.special = false;
      }
      added.push_back(std::move(a));
    }
  }

  bool nfc = false;
  if (root.contains("normalizer") && !root["normalizer"].is_null()) {
    const json& n = root["normalizer"];
    const std::string nt = n.is_object() ? r.str(r.get(n, "type", "normalizer."), "normalizer.type") : "";
    if (nt != "NFC") r.fail("normalizer.type", "'" + nt + "' is not supported; expected null or 'NFC'");
    nfc = true;
  }

  const json& pt = r.get(root, "pre_tokenizer", "");
  if (!pt.is_object()) r.fail("pre_tokenizer", "expected an object");
  const std::string ptt = r.str(r.get(pt, "type", "pre_tokenizer."), "pre_tokenizer.type");
  if (ptt != "Sequence") r.fail("pre_tokenizer.type", "'" + ptt + "' is not supported; expected the Qwen2 Sequence[Split, ByteLevel]");
  const json& seq = r.get(pt, "pretokenizers", "pre_tokenizer.");
  if (!seq.is_array() || seq.size() != 2) r.fail("pre_tokenizer.pretokenizers", "expected [Split, ByteLevel]");
  {
    const std::string f = "pre_tokenizer.pretokenizers[0]";
    const json& split = seq[0];
    if (!split.is_object() || split.value("type", "") != "Split") r.fail(f + ".type", "expected 'Split'");
    const json& pat = r.get(split, "pattern", f + ".");
    const std::string rx = pat.is_object() && pat.contains("Regex") ? r.str(pat["Regex"], f + ".pattern.Regex") : "";
    if (rx != kQwen2Pattern) r.fail(f + ".pattern.Regex", "'" + rx + "' is not the Qwen2 split pattern (the only one implemented)");
    if (split.value("behavior", "") != "Isolated") r.fail(f + ".behavior", "expected 'Isolated'");
    if (split.value("invert", false)) r.fail(f + ".invert", "true is not supported");
  }
  r.byte_level(seq[1], "pre_tokenizer.pretokenizers[1]");
  const json& dec = r.get(root, "decoder", "");
  if (!dec.is_object() || dec.value("type", "") != "ByteLevel") {
    r.fail("decoder.type", dec.dump() + " is not supported; expected ByteLevel");
  }

  try {
    return Tokenizer(std::move(vocab), std::move(merges), std::move(added), nfc);
  } catch (const TokenizerError& e) {
    throw TokenizerError(origin + ": " + e.what());
  }
}
}  // namespace

std::string Tokenizer::to_json_text() const {
  ojson byte_level = {{"type", "ByteLevel"}, {"add_prefix_space", false}, {"trim_offsets", false},
                      {"use_regex", false}};
  ojson root;
  root["version"] = "1.0";
  root["truncation"] = nullptr;
  root["padding"] = nullptr;
  ojson added = ojson::array();
  for (const auto& a : added_) {
    added.push_back({{"id", a.id}, {"content", a.content}, {"single_word", false}, {"lstrip", false},
                     {"rstrip", false}, {"normalized", false}, {"special", a.special}});
  }
  root["added_tokens"] = added;
  root["normalizer"] = nfc_ ? ojson{{"type", "NFC"}} : ojson(nullptr);
  root["pre_tokenizer"] = {
      {"type", "Sequence"},
      {"pretokenizers",
       {{{"type", "Split"}, {"pattern", {{"Regex", kQwen2Pattern}}}, {"behavior", "Isolated"}, {"invert", false}},
        byte_level}}};
  root["post_processor"] = byte_level;
  root["decoder"] = byte_level;
  ojson model;
  model["type"] = "BPE";
  model["dropout"] = nullptr;
  model["unk_token"] = nullptr;
  model["continuing_subword_prefix"] = "";
  model["end_of_word_suffix"] = "";
  model["fuse_unk"] = false;
  model["byte_fallback"] = false;
  ojson vocab = ojson::object();
  std::vector<std::pair<int32_t, const std::string*>> by_id;
  by_id.reserve(vocab_.size());
  for (const auto& [tok, id] : vocab_) by_id.emplace_back(id, &tok);
  std::sort(by_id.begin(), by_id.end());
  for (const auto& [id, tok] : by_id) vocab[*tok] = id;
  model["vocab"] = std::move(vocab);
  ojson merges = ojson::array();
  for (const auto& [a, b] : merges_) merges.push_back(a + " " + b);
  model["merges"] = std::move(merges);
  root["model"] = std::move(model);
  return root.dump(2) + "\n";
}

void Tokenizer::save(const std::string& path) const {
  const std::string text = to_json_text();
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw TokenizerError("cannot write '" + tmp + "'");
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    out.flush();
    if (!out) {
      std::remove(tmp.c_str());
      throw TokenizerError("write to '" + tmp + "' failed");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw TokenizerError("cannot rename '" + tmp + "' to '" + path + "'");
  }
}

void Tokenizer::encode_piece(std::string_view piece_bytes, std::vector<int32_t>& out) const {
  std::vector<int32_t> sym;
  sym.reserve(piece_bytes.size());
  for (unsigned char b : piece_bytes) sym.push_back(byte_id_[b]);
  // Repeatedly apply the lowest-ranked merge present, leftmost first on equal rank: HF's order.
  // Quadratic in the piece length, which the pre-tokenizer keeps short (words, single digits).
  while (sym.size() >= 2) {
    int32_t best_rank = std::numeric_limits<int32_t>::max(), best_id = -1;
    size_t best_at = 0;
    for (size_t k = 0; k + 1 < sym.size(); ++k) {
      auto it = merge_rank_.find(pair_key(sym[k], sym[k + 1]));
      if (it != merge_rank_.end() && it->second.first < best_rank) {
        best_rank = it->second.first;
        best_id = it->second.second;
        best_at = k;
      }
    }
    if (best_id < 0) break;
    sym[best_at] = best_id;
    sym.erase(sym.begin() + static_cast<std::ptrdiff_t>(best_at) + 1);
  }
  out.insert(out.end(), sym.begin(), sym.end());
}

std::vector<int32_t> Tokenizer::encode(std::string_view text) const {
  std::vector<std::string_view> contents;
  contents.reserve(added_.size());
  for (const auto& a : added_) contents.emplace_back(a.content);
  std::vector<int32_t> out;
  out.reserve(text.size() / 3 + 1);
  size_t seg_start = 0;
  detail::split_added(text, contents, [&](std::string_view seg, int k) {
    if (k >= 0) {
      out.push_back(added_[static_cast<size_t>(k)].id);
    } else {
      std::string normalized;
      std::string_view s = seg;
      try {
        if (nfc_) {
          normalized = detail::nfc_normalize(seg);
          s = normalized;
        }
        for (std::string_view piece : qwen2_pretokenize(s)) encode_piece(piece, out);
      } catch (const TokenizerError& e) {
        throw TokenizerError("encode: in the text segment starting at byte " + std::to_string(seg_start) + ": " + e.what());
      }
    }
    seg_start += seg.size();
  });
  return out;
}

std::string Tokenizer::decode(const std::vector<int32_t>& ids, bool skip_special) const {
  std::string out;
  for (size_t k = 0; k < ids.size(); ++k) {
    const int32_t id = ids[k];
    if (id < 0 || id >= vocab_size()) {
      throw TokenizerError("decode: ids[" + std::to_string(k) + "] = " + std::to_string(id) +
                           " is outside the vocabulary [0, " + std::to_string(vocab_size()) + ")");
    }
    if (special_[id] && skip_special) continue;
    const bool is_added = id_bytes_[id].empty();  // BPE tokens always decode to >= 1 byte
    out += is_added ? id_to_token_[id] : id_bytes_[id];
  }
  return out;
}

int32_t Tokenizer::token_to_id(std::string_view token) const {
  for (const auto& a : added_) {
    if (a.content == token) return a.id;
  }
  auto it = vocab_.find(std::string(token));
  return it == vocab_.end() ? -1 : it->second;
}

const std::string& Tokenizer::id_to_token(int32_t id) const {
  if (id < 0 || id >= vocab_size()) {
    throw TokenizerError("id " + std::to_string(id) + " is outside the vocabulary [0, " +
                         std::to_string(vocab_size()) + ")");
  }
  return id_to_token_[id];
}

bool Tokenizer::is_special(int32_t id) const {
  return id >= 0 && id < vocab_size() && special_[id] != 0;
}

}  // namespace insightmap::model
