// Fuzz target: the tokenizer.json loader (model/tokenizer.hpp, Tokenizer::from_json_text, the
// in-memory path of Tokenizer::load) of every checkpoint, then the loaded tokenizer at work.
//
// TokenizerError (a std::runtime_error) is the documented failure of loading. Once a tokenizer
// loaded, its promises must hold for it: encode() of valid UTF-8 does not throw and decode(encode(s))
// == s (unless it normalises to NFC), and to_json_text() loads back to the same vocabulary and merges.
#include "fuzz_util.hpp"

#include "insightmap/model/tokenizer.hpp"

#include <algorithm>
#include <optional>

namespace {

namespace fuzz = insightmap::fuzz;
using insightmap::model::Tokenizer;
using insightmap::model::TokenizerError;

void expect_round_trip(const Tokenizer& t, std::string_view text) {
  std::vector<int32_t> ids;
  std::string back;
  try {
    ids = t.encode(text);
    back = t.decode(ids);
  } catch (const TokenizerError& e) {
    fuzz::property_failed(std::string("encode/decode of valid UTF-8 threw: ") + e.what());
  }
  if (!t.nfc() && back != text) fuzz::property_failed("decode(encode(s)) != s for s = '" + std::string(text) + "'");
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  std::optional<Tokenizer> t;
  try {
    t.emplace(Tokenizer::from_json_text(fuzz::as_text(data, size), "fuzz"));
  } catch (const TokenizerError&) {
    return 0;
  }
  expect_round_trip(*t, "Go to the kitchen, then turn left 30\xc2\xb0 <|im_end|>\n");
  const std::string_view head = fuzz::as_text(data, std::min<size_t>(size, 256));
  if (!insightmap::model::invalid_utf8_offset(head)) expect_round_trip(*t, head);

  std::optional<Tokenizer> again;
  try {
    again.emplace(Tokenizer::from_json_text(t->to_json_text(), "fuzz (saved)"));
  } catch (const TokenizerError& e) {
    fuzz::property_failed(std::string("a loaded tokenizer's to_json_text() does not load: ") + e.what());
  }
  if (again->vocab_size() != t->vocab_size() || again->merges() != t->merges() ||
      again->added_tokens().size() != t->added_tokens().size())
    fuzz::property_failed("to_json_text() loads back to a different vocabulary, merges or added tokens");
  return 0;
}
