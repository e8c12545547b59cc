// Tokenizer tests: byte-level alphabet, the Qwen2 pre-tokenizer against golden splits made by an
// independent regex engine, known ids from a hand-built tokenizer.json, special tokens, round
// trips, tokenizer.json I/O and malformed files.
#include "insightmap/model/tokenizer.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <sstream>

namespace im = insightmap::model;
using json = nlohmann::json;

namespace {

const std::string kData = std::string(INSIGHTMAP_TEST_DATA) + "/tokenizer/";

std::string slurp(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// Error message of from_json_text on `j`, or "" if it loaded.
std::string load_error(const json& j) {
  try {
    im::Tokenizer::from_json_text(j.dump(), "bad.json");
  } catch (const im::TokenizerError& e) {
    return e.what();
  }
  return "";
}

// A small mixed corpus: English with contractions and numbers, accents, CJK, emoji, code-ish
// lines and whitespace runs; deterministic.
std::string corpus() {
  const char* lines[] = {
      "The robot's map shows the kitchen; it's 3 metres from the door.\n",
      "We'll turn left, then we've 12 steps to go. I'm sure they're right!\n",
      "Café naïve résumé — déjà vu.\n",
      "机器人在厨房里。地图显示门在左边。\n",
      "Emoji: 🤖🗺️ 👍🏽 done\n",
      "    indented   code(x, y) = x + y;  \n\n",
      "Go to the chair near the table and stop at 0.5 m.\n",
  };
  std::string s;
  for (int rep = 0; rep < 30; ++rep) {
    for (const char* l : lines) s += l;
    s += "Step " + std::to_string(rep * 37) + ": move forward 0." + std::to_string(rep % 10) + " m\n";
  }
  return s;
}

const im::Tokenizer& trained() {
  static const im::Tokenizer tok = [] {
    im::BpeTrainerConfig cfg;
    cfg.vocab_size = 600;
    return im::train_bpe({corpus()}, cfg);
  }();
  return tok;
}

// Obviously-correct reference trainer: recounts every pair of every word before each merge.
std::vector<std::pair<std::string, std::string>> reference_merges(const std::vector<std::string>& texts,
                                                                  int n_merges, int64_t min_freq) {
  std::map<std::string, int64_t> counts;
  for (const auto& t : texts) {
    for (auto piece : im::qwen2_pretokenize(t)) ++counts[std::string(piece)];
  }
  // Ids as the trainer assigns them: bytes in code point order, then merges in order.
  std::vector<std::pair<char32_t, int>> alpha;
  for (int b = 0; b < 256; ++b) alpha.emplace_back(im::byte_to_unicode(static_cast<uint8_t>(b)), b);
  std::sort(alpha.begin(), alpha.end());
  std::map<std::string, int> id;
  std::vector<std::string> tok;
  for (auto& [cp, b] : alpha) {
    std::string ch = im::bytes_to_unicode_string(std::string(1, static_cast<char>(b)));
    id[ch] = static_cast<int>(tok.size());
    tok.push_back(ch);
  }
  std::vector<std::pair<std::vector<int>, int64_t>> words;
  for (auto& [w, c] : counts) {
    std::vector<int> s;
    for (unsigned char b : w) s.push_back(id[im::bytes_to_unicode_string(std::string(1, static_cast<char>(b)))]);
    words.emplace_back(s, c);
  }
  std::vector<std::pair<std::string, std::string>> merges;
  for (int m = 0; m < n_merges; ++m) {
    std::map<std::pair<int, int>, int64_t> pc;
    for (auto& [s, c] : words) {
      for (size_t k = 0; k + 1 < s.size(); ++k) pc[{s[k], s[k + 1]}] += c;
    }
    std::pair<int, int> best{-1, -1};
    int64_t best_c = 0;
    for (auto& [p, c] : pc) {
      if (c > best_c) {  // map order: the smallest pair wins ties
        best_c = c;
        best = p;
      }
    }
    if (best_c < min_freq || best_c == 0) break;
    std::string merged = tok[best.first] + tok[best.second];
    merges.emplace_back(tok[best.first], tok[best.second]);
    int nid;
    if (id.count(merged)) {
      nid = id[merged];
    } else {
      nid = static_cast<int>(tok.size());
      id[merged] = nid;
      tok.push_back(merged);
    }
    for (auto& [s, c] : words) {
      std::vector<int> o;
      for (size_t k = 0; k < s.size();) {
        if (k + 1 < s.size() && s[k] == best.first && s[k + 1] == best.second) {
          o.push_back(nid);
          k += 2;
        } else {
          o.push_back(s[k++]);
        }
      }
      s = o;
    }
  }
  return merges;
}

}  // namespace

TEST(TokenizerBytes, Gpt2ByteTableIsABijectionWithTheKnownFixedPoints) {
  EXPECT_EQ(im::byte_to_unicode(' '), U'\u0120');   // 'Ġ'
  EXPECT_EQ(im::byte_to_unicode('\n'), U'\u010A');  // 'Ċ'
  EXPECT_EQ(im::byte_to_unicode('A'), U'A');
  EXPECT_EQ(im::byte_to_unicode(0xAD), U'\u0143');  // soft hyphen is remapped
  EXPECT_EQ(im::byte_to_unicode(0xFF), U'\u00FF');
  std::set<char32_t> seen;
  std::string all;
  for (int b = 0; b < 256; ++b) {
    seen.insert(im::byte_to_unicode(static_cast<uint8_t>(b)));
    all.push_back(static_cast<char>(b));
  }
  EXPECT_EQ(seen.size(), 256u);
  EXPECT_EQ(im::unicode_string_to_bytes(im::bytes_to_unicode_string(all)), all);
  EXPECT_THROW(im::unicode_string_to_bytes("中"), im::TokenizerError);
}

TEST(TokenizerPretokenize, MatchesGoldenSplitsOfAnIndependentRegexEngine) {
  // 425 strings (ASCII, contractions in both cases, digits, CR/LF runs, NBSP, U+3000, U+2028,
  // U+0085, combining marks, Nl/No numbers, CJK, emoji) split by Python's `regex` module with the
  // Qwen2 pattern.
  const json golden = json::parse(slurp(kData + "pretokenize_cases.json"));
  ASSERT_GE(golden["cases"].size(), 400u);
  for (const auto& c : golden["cases"]) {
    const std::string text = c["text"];
    std::vector<std::string> got;
    for (auto p : im::qwen2_pretokenize(text)) got.emplace_back(p);
    EXPECT_EQ(got, c["pieces"].get<std::vector<std::string>>()) << "text: " << json(text).dump();
  }
}

TEST(TokenizerPretokenize, DigitsAreSingleAndContractionsSplit) {
  auto split = [](const std::string& s) {
    std::vector<std::string> v;
    for (auto p : im::qwen2_pretokenize(s)) v.emplace_back(p);
    return v;
  };
  EXPECT_EQ(split("a 2024"), (std::vector<std::string>{"a", " ", "2", "0", "2", "4"}));
  EXPECT_EQ(split("they're I'M"), (std::vector<std::string>{"they", "'re", " I", "'M"}));
  EXPECT_EQ(split("x  \n\n y"), (std::vector<std::string>{"x", "  \n\n", " y"}));
  EXPECT_EQ(split("hi   there"), (std::vector<std::string>{"hi", "  ", " there"}));
  EXPECT_THROW(im::qwen2_pretokenize(std::string("ok\xC3(", 4)), im::TokenizerError);
}

TEST(Tokenizer, HandBuiltFileGivesKnownIds) {
  // tiny_tokenizer.json: 256 byte tokens in GPT-2 order ('d' 67, 'l' 75, 'Ġ' 220), then merges
  // he 256, ll 257, hell 258, hello 259, Ġw 260, or 261, Ġwor 262, el 263, 12 264 (rank order),
  // then the five specials 265..269. Merges alternate "a b" and [a, b] forms.
  const auto tok = im::Tokenizer::load(kData + "tiny_tokenizer.json");
  EXPECT_EQ(tok.vocab_size(), 270);
  EXPECT_EQ(tok.encode("hello world"), (std::vector<int32_t>{259, 262, 75, 67}));
  // (h,e) outranks (e,l): "hel" is he+l, while "el" alone merges.
  EXPECT_EQ(tok.encode("hel"), (std::vector<int32_t>{256, 75}));
  EXPECT_EQ(tok.encode("el"), (std::vector<int32_t>{263}));
  // The pre-tokenizer isolates digits, so the "1 2" merge can never apply.
  EXPECT_EQ(tok.encode("123"), (std::vector<int32_t>{16, 17, 18}));
  EXPECT_EQ(tok.encode("Hello"), (std::vector<int32_t>{39, 68, 257, 78}));
  EXPECT_EQ(tok.encode("<|im_start|>hello<|im_end|>"), (std::vector<int32_t>{266, 259, 267}));
  EXPECT_EQ(tok.token_to_id("<|vision_end|>"), 269);
  EXPECT_EQ(tok.token_to_id("Ġwor"), 262);
  EXPECT_EQ(tok.token_to_id("nope"), -1);
  EXPECT_EQ(tok.decode({259, 262, 75, 67}), "hello world");
}

TEST(Tokenizer, SpecialTokensAreNeverSplit) {
  const auto& tok = trained();
  const int32_t s = tok.token_to_id("<|im_start|>"), e = tok.token_to_id("<|im_end|>");
  const int32_t vs = tok.token_to_id("<|vision_start|>"), ve = tok.token_to_id("<|vision_end|>");
  ASSERT_GE(s, 0);
  const auto ids = tok.encode("<|im_start|>user\nGo<|im_end|><|im_start|><|vision_start|><|vision_end|>");
  EXPECT_EQ(std::count(ids.begin(), ids.end(), s), 2);
  EXPECT_EQ(std::count(ids.begin(), ids.end(), e), 1);
  EXPECT_EQ(ids.front(), s);
  EXPECT_EQ(ids[ids.size() - 2], vs);
  EXPECT_EQ(ids.back(), ve);
  // A partial special token is ordinary text.
  const auto partial = tok.encode("<|im_sta");
  EXPECT_EQ(std::count(partial.begin(), partial.end(), s), 0);
  EXPECT_EQ(tok.decode(partial), "<|im_sta");
  // skip_special drops exactly the specials.
  EXPECT_EQ(tok.decode(tok.encode("<|im_start|>hi there<|im_end|>"), true), "hi there");
  EXPECT_EQ(tok.decode(tok.encode("<|im_start|>hi<|endoftext|>")), "<|im_start|>hi<|endoftext|>");
}

TEST(Tokenizer, RoundTripsAllKindsOfText) {
  const auto& tok = trained();
  const auto tiny = im::Tokenizer::load(kData + "tiny_tokenizer.json");
  const std::vector<std::string> texts = {
      "The quick brown fox jumps over the lazy dog.",
      "Crème brûlée, façade, Ångström, Ελληνικά, русский",
      "机器人看到了一把椅子。日本語のテキスト",
      "robots 🤖🤖 and flags 🇯🇵 and skin tones 👍🏽 zwj 👨‍👩‍👧",
      "   leading, trailing   ", "tabs\t\t and\u00a0nbsp\u3000ideographic space",
      "line one\nline two\r\nline three\n\n\n", "\n", " ", "",
      "digits 0123456789 and 3.14159 and ١٢٣",
      "we'll they've I'm you're it's don't HE'S O'Neill",
      "mixed <|im_start|>user\ncontent<|im_end|>\n<|vision_start|><|vision_end|>",
  };
  for (const auto& t : texts) {
    EXPECT_EQ(tok.decode(tok.encode(t)), t) << t;
    EXPECT_EQ(tiny.decode(tiny.encode(t)), t) << t;
  }
  // Trained merges compress the training text well below one token per byte.
  const std::string c = corpus();
  const auto ids = tok.encode(c);
  EXPECT_EQ(tok.decode(ids), c);
  EXPECT_LT(ids.size() * 3, c.size());
}

TEST(Tokenizer, RejectsInvalidUtf8AndBadIds) {
  const auto& tok = trained();
  try {
    tok.encode(std::string("abc\xFF", 4));
    FAIL() << "expected an error";
  } catch (const im::TokenizerError& e) {
    EXPECT_NE(std::string(e.what()).find("byte offset 3"), std::string::npos) << e.what();
  }
  try {
    tok.decode({1, 100000});
    FAIL() << "expected an error";
  } catch (const im::TokenizerError& e) {
    EXPECT_NE(std::string(e.what()).find("ids[1] = 100000"), std::string::npos) << e.what();
  }
}

// Issue 18: ids come from an untrusted tokenizer.json. A single id of 2^31-1 must be a named
// density error before anything is sized by it (it used to size four vectors by it: ~80 GB).
TEST(Tokenizer, HugeSparseIdIsANamedErrorNotAnAllocation) {
  std::unordered_map<std::string, int32_t> vocab;
  for (int b = 0; b < 256; ++b) {
    vocab[im::bytes_to_unicode_string(std::string(1, static_cast<char>(b)))] = b;
  }
  vocab["Ġthe"] = 2147483647;
  try {
    im::Tokenizer tok(vocab, {}, {}, false);
    FAIL() << "expected an error";
  } catch (const im::TokenizerError& e) {
    EXPECT_NE(std::string(e.what()).find("2147483647"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("257"), std::string::npos) << e.what();
  }
  std::vector<im::AddedToken> added{{2000000000, "<|huge|>", true}};
  vocab.erase("Ġthe");
  try {
    im::Tokenizer tok(vocab, {}, added, false);
    FAIL() << "expected an error";
  } catch (const im::TokenizerError& e) {
    EXPECT_NE(std::string(e.what()).find("2000000000"), std::string::npos) << e.what();
  }
}

TEST(Tokenizer, NfcNormalizerComposesBeforeSplitting) {
  json j = json::parse(slurp(kData + "tiny_tokenizer.json"));
  j["normalizer"] = {{"type", "NFC"}};
  const auto tok = im::Tokenizer::from_json_text(j.dump(), "nfc.json");
  EXPECT_EQ(tok.encode("e\u0301"), tok.encode("\u00e9"));
  EXPECT_EQ(tok.decode(tok.encode("e\u0301")), "\u00e9");
}

TEST(BpeTrainer, ReproducesAHandComputedMergeSequence) {
  // "abab abab ab" -> words abab:1, Ġabab:1, Ġab:1.
  // pairs (a,b)=5 -> merge "a b"; then (Ġ,ab)=2 ties (ab,ab)=2 and wins as the smaller id pair
  // (Ġ is 220, ab 256); then at count 1 (ab,ab) (256,256) beats (Ġab,ab) (257,256).
  im::BpeTrainerConfig cfg;
  cfg.vocab_size = 400;
  cfg.min_frequency = 2;
  auto tok = im::train_bpe({"abab abab ab"}, cfg);
  using M = std::vector<std::pair<std::string, std::string>>;
  EXPECT_EQ(tok.merges(), (M{{"a", "b"}, {"Ġ", "ab"}}));
  cfg.min_frequency = 1;
  tok = im::train_bpe({"abab abab ab"}, cfg);
  EXPECT_EQ(tok.merges(), (M{{"a", "b"}, {"Ġ", "ab"}, {"ab", "ab"}, {"Ġab", "ab"}}));
  EXPECT_EQ(tok.token_to_id("ab"), 256);
  EXPECT_EQ(tok.token_to_id("Ġabab"), 259);
  // Specials sit at the end, in the fixed order.
  EXPECT_EQ(tok.vocab_size(), 256 + 4 + 5);
  EXPECT_EQ(tok.token_to_id("<|endoftext|>"), 260);
  EXPECT_EQ(tok.token_to_id("<|vision_end|>"), 264);
  EXPECT_EQ(tok.encode("abab"), (std::vector<int32_t>{258}));
  // Overlapping pairs: "aaaa aaa" counts (a,a) 3+2 times; merges a+a, Ġ+aa, aa+aa, Ġaa+a.
  tok = im::train_bpe({"aaaa aaa"}, cfg);
  EXPECT_EQ(tok.merges(), (M{{"a", "a"}, {"Ġ", "aa"}, {"aa", "aa"}, {"Ġaa", "a"}}));
  // The vocabulary cap: room for exactly two merges.
  cfg.vocab_size = 256 + 2 + 5;
  tok = im::train_bpe({"abab abab ab"}, cfg);
  EXPECT_EQ(tok.merges().size(), 2u);
  EXPECT_EQ(tok.vocab_size(), cfg.vocab_size);
}

TEST(BpeTrainer, IncrementalCountsAgreeWithFullRecount) {
  const std::string c = corpus().substr(0, 3000);
  im::BpeTrainerConfig cfg;
  cfg.vocab_size = 256 + 5 + 150;
  cfg.min_frequency = 2;
  const auto tok = im::train_bpe({c}, cfg);
  EXPECT_EQ(tok.merges(), reference_merges({c}, 150, 2));
  EXPECT_GT(tok.merges().size(), 100u);
}

TEST(BpeTrainer, IsDeterministicAndValidatesItsConfig) {
  im::BpeTrainerConfig cfg;
  cfg.vocab_size = 500;
  EXPECT_EQ(im::train_bpe({corpus()}, cfg).to_json_text(), im::train_bpe({corpus()}, cfg).to_json_text());
  cfg.vocab_size = 200;
  try {
    im::train_bpe({"x"}, cfg);
    FAIL() << "expected an error";
  } catch (const im::TokenizerError& e) {
    EXPECT_NE(std::string(e.what()).find("vocab_size 200"), std::string::npos) << e.what();
  }
}

TEST(TokenizerJson, WriteThenReadIsIdentical) {
  const auto& tok = trained();
  const std::string path = testing::TempDir() + "/tok_roundtrip.json";
  tok.save(path);
  const auto back = im::Tokenizer::load(path);
  EXPECT_EQ(back.to_json_text(), tok.to_json_text());
  EXPECT_EQ(slurp(path), tok.to_json_text());
  EXPECT_EQ(back.merges(), tok.merges());
  EXPECT_EQ(back.vocab_size(), tok.vocab_size());
  for (int32_t id = 0; id < tok.vocab_size(); ++id) ASSERT_EQ(back.id_to_token(id), tok.id_to_token(id));
  const std::string text = "Go to the chair, it's 3 m away. 机器人 🤖";
  EXPECT_EQ(back.encode(text), tok.encode(text));
  // The hand-written file survives a rewrite too (its [a, b] merges come back as "a b").
  const auto tiny = im::Tokenizer::load(kData + "tiny_tokenizer.json");
  const auto tiny2 = im::Tokenizer::from_json_text(tiny.to_json_text(), "rewrite");
  EXPECT_EQ(tiny2.to_json_text(), tiny.to_json_text());
  EXPECT_EQ(tiny2.encode("hello world 12"), tiny.encode("hello world 12"));
  // HF schema essentials a `tokenizers` loader needs.
  const json j = json::parse(tok.to_json_text());
  EXPECT_EQ(j["model"]["type"], "BPE");
  EXPECT_EQ(j["decoder"]["type"], "ByteLevel");
  EXPECT_EQ(j["pre_tokenizer"]["pretokenizers"][0]["type"], "Split");
  EXPECT_EQ(j["added_tokens"][0]["content"], "<|endoftext|>");
  EXPECT_EQ(j["added_tokens"][0]["special"], true);
  std::remove(path.c_str());
}

TEST(TokenizerJson, MalformedFilesNameTheBadField) {
  const json good = json::parse(slurp(kData + "tiny_tokenizer.json"));
  ASSERT_EQ(load_error(good), "");
  auto expect_field = [&](json j, const std::string& field) {
    const std::string err = load_error(j);
    EXPECT_NE(err.find(field), std::string::npos) << "want '" << field << "' in: " << err;
  };
  json j = good;
  j["model"]["type"] = "WordPiece";
  expect_field(j, "model.type");
  j = good;
  j["model"].erase("vocab");
  expect_field(j, "model.vocab: missing");
  j = good;
  j["model"]["merges"][3] = 42;
  expect_field(j, "model.merges[3]");
  j = good;
  j["model"]["merges"][2] = "heq ll";
  expect_field(j, "model.merges[2]: token 'heq'");
  j = good;
  j["model"]["merges"][0] = "hel";
  expect_field(j, "model.merges[0]");
  j = good;
  j["model"]["vocab"]["h"] = "x";
  expect_field(j, "model.vocab['h']");
  j = good;
  j["model"]["vocab"].erase("Ġ");
  expect_field(j, "model.vocab");
  j = good;
  j["added_tokens"][1].erase("id");
  expect_field(j, "added_tokens[1].id: missing");
  j = good;
  j["added_tokens"][2]["id"] = 5;
  expect_field(j, "added_tokens[2].id");
  j = good;
  j["pre_tokenizer"]["pretokenizers"][0]["pattern"]["Regex"] = "\\w+";
  expect_field(j, "pre_tokenizer.pretokenizers[0].pattern.Regex");
  j = good;
  j["pre_tokenizer"]["pretokenizers"][1]["use_regex"] = true;
  expect_field(j, "pre_tokenizer.pretokenizers[1].use_regex");
  j = good;
  j["pre_tokenizer"]["pretokenizers"][1]["use_regex"] = "no";
  expect_field(j, "bad.json: malformed tokenizer.json");
  j = good;
  j["decoder"] = nullptr;
  expect_field(j, "decoder");
  j = good;
  j["normalizer"] = {{"type", "Lowercase"}};
  expect_field(j, "normalizer.type");
  try {
    im::Tokenizer::from_json_text("{\"model\": ", "cut.json");
    FAIL() << "expected an error";
  } catch (const im::TokenizerError& e) {
    EXPECT_NE(std::string(e.what()).find("cut.json: not valid JSON"), std::string::npos) << e.what();
  }
  EXPECT_THROW(im::Tokenizer::load(kData + "does_not_exist.json"), im::TokenizerError);
}

TEST(Tokenizer, InvalidUtf8OffsetFindsTheFirstBadSequence) {
  EXPECT_FALSE(im::invalid_utf8_offset("plain ascii").has_value());
  EXPECT_FALSE(im::invalid_utf8_offset("caf\xc3\xa9 \xf0\x9f\x99\x82").has_value());  // é and an emoji
  EXPECT_EQ(im::invalid_utf8_offset("ab\xff"), 2u);
  EXPECT_EQ(im::invalid_utf8_offset("a\xc0\xaf"), 1u);          // overlong '/'
  EXPECT_EQ(im::invalid_utf8_offset("xy\xed\xa0\x80"), 2u);     // surrogate
  EXPECT_EQ(im::invalid_utf8_offset("\xe2\x82"), 0u);           // truncated
}
