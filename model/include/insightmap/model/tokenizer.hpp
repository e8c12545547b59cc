// Byte-level BPE tokenizer in the Hugging Face `tokenizer.json` schema, as Qwen2 (and so BAGEL)
// uses it:
//   1. added tokens (`<|im_start|>`, `<|im_end|>`, ...) are matched in the raw text first and are
//      never split;
//   2. the rest is optionally NFC-normalised (when the file says `"normalizer": {"type": "NFC"}`),
//   3. split by the Qwen2 pre-tokenizer regex (implemented by hand over code points, see
//      qwen2_pretokenize),
//   4. each piece's UTF-8 bytes are mapped to printable characters by GPT-2's byte-to-unicode
//      table and merged by BPE in merge-rank order.
// Decoding maps token characters back to bytes; added tokens decode to their content.
// Ids are int32; the vocabulary is dense (0 .. vocab_size()-1, no holes). A Tokenizer is immutable
// after construction: its const methods may be called from several threads at once.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

namespace insightmap::model {

struct TokenizerError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// The special tokens BAGEL's Qwen2 tokenizer adds; the trainer appends them in this order at the
// end of the vocabulary.
const std::vector<std::string>& default_special_tokens();

// ---- byte-level building blocks (exposed for tests and the trainer) ----

// GPT-2's byte -> code point table: printable Latin-1 bytes map to themselves, the other 68 bytes
// to U+0100.. in increasing byte order (so ' ' -> 'Ġ' U+0120, '\n' -> 'Ċ' U+010A).
char32_t byte_to_unicode(uint8_t b);
// UTF-8 string of the mapped characters of `bytes`.
std::string bytes_to_unicode_string(std::string_view bytes);
// Inverse; throws TokenizerError naming the character if one is outside the byte-level alphabet.
std::string unicode_string_to_bytes(std::string_view mapped);

// Byte offset of the first invalid UTF-8 sequence in `text` (overlong forms, surrogates and code
// points past U+10FFFF count as invalid), or nullopt when all of it is valid. What encode() would
// refuse, for callers that must name a bad field before tokenizing (the server's text fields).
std::optional<std::size_t> invalid_utf8_offset(std::string_view text);

// Splits valid UTF-8 `text` as HF's Split(Regex, Isolated) with the Qwen2 pattern
//   (?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}| ?[^\s\p{L}\p{N}]+[\r\n]*|
//   \s*[\r\n]+|\s+(?!\S)|\s+
// would, with \p{L}/\p{N} the Unicode general categories and \s Unicode White_Space.
// The pieces concatenate back to `text`. Throws TokenizerError on invalid UTF-8 (names the byte
// offset).
std::vector<std::string_view> qwen2_pretokenize(std::string_view text);

struct AddedToken {
  int32_t id = 0;
  std::string content;
  bool special = true;  // decode(skip_special=true) drops special tokens
};

class Tokenizer {
 public:
  // `vocab`: token string (byte-level characters, UTF-8) -> id; `merges`: pairs in rank order
  // (rank 0 first); `added`: tokens matched before pre-tokenisation, ids may lie inside the vocab
  // (then they share the id) or after it. Validates: ids dense from 0, every single byte's
  // character present, every merge's parts and concatenation present. Throws TokenizerError naming
  // the bad entry.
  Tokenizer(std::unordered_map<std::string, int32_t> vocab,
            std::vector<std::pair<std::string, std::string>> merges,
            std::vector<AddedToken> added, bool nfc = false);

  // Reads a HF tokenizer.json. Accepts model.type "BPE", model.merges as "a b" strings or
  // [a, b] pairs, a ByteLevel pre-tokenizer (alone with use_regex false, or in a Sequence after a
  // Split with the Qwen2 pattern), decoder ByteLevel, normalizer null or NFC. Throws
  // TokenizerError naming the file and the bad field (e.g. "model.merges[12]").
  static Tokenizer load(const std::string& path);
  static Tokenizer from_json_text(std::string_view json_text, const std::string& origin);

  // HF schema that `tokenizers` loads (Qwen2 layout: Sequence[Split, ByteLevel] pre-tokenizer,
  // ByteLevel decoder, merges as "a b" strings). Deterministic: vocab in id order.
  std::string to_json_text() const;
  // Atomic: written to PATH.tmp.<pid> and renamed.
  void save(const std::string& path) const;

  // Text (UTF-8) -> ids. Throws TokenizerError on invalid UTF-8 outside added tokens.
  std::vector<int32_t> encode(std::string_view text) const;
  // Ids -> bytes. Byte-level tokens can end inside a UTF-8 sequence, so the result is the exact
  // byte string (not repaired); decode(encode(s)) == s for every valid UTF-8 s (without NFC).
  // Throws TokenizerError naming an id outside [0, vocab_size()).
  std::string decode(const std::vector<int32_t>& ids, bool skip_special = false) const;

  int32_t vocab_size() const { return static_cast<int32_t>(id_to_token_.size()); }
  size_t num_merges() const { return merges_.size(); }
  // -1 when absent. Looks in added tokens first, then the BPE vocabulary.
  int32_t token_to_id(std::string_view token) const;
  const std::string& id_to_token(int32_t id) const;  // throws on a bad id
  bool is_special(int32_t id) const;
  const std::vector<AddedToken>& added_tokens() const { return added_; }
  const std::vector<std::pair<std::string, std::string>>& merges() const { return merges_; }
  bool nfc() const { return nfc_; }

 private:
  void encode_piece(std::string_view piece_bytes, std::vector<int32_t>& out) const;

  std::unordered_map<std::string, int32_t> vocab_;          // BPE tokens
  std::vector<std::string> id_to_token_;                     // every id (BPE or added)
  std::vector<std::string> id_bytes_;                        // decoded bytes per BPE id
  std::vector<std::pair<std::string, std::string>> merges_;  // rank order
  // (left id << 32 | right id) -> (rank, merged id)
  std::unordered_map<uint64_t, std::pair<int32_t, int32_t>> merge_rank_;
  int32_t byte_id_[256] = {};
  std::vector<AddedToken> added_;
  std::vector<int8_t> special_;  // per id: 1 if a special added token
  bool nfc_ = false;
};

struct BpeTrainerConfig {
  int32_t vocab_size = 2048;   // total, special tokens included; >= 256 + specials
  int64_t min_frequency = 2;   // a pair seen fewer times than this is never merged
  std::vector<std::string> special_tokens = default_special_tokens();
};

// Learns byte-level BPE merges from `texts` (each pre-tokenised with qwen2_pretokenize after the
// special tokens are cut out): ids 0..255 are the byte characters in code point order (GPT-2's
// order), then one id per merge in learning order, then the special tokens at the last ids.
// Each step merges the most frequent adjacent pair (ties: the smaller (left id, right id)), so the
// result is deterministic. Pair counts are updated incrementally from the words a merge touched.
Tokenizer train_bpe(const std::vector<std::string>& texts, const BpeTrainerConfig& config);

}  // namespace insightmap::model
