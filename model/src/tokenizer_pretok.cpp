// Byte-level alphabet (GPT-2's byte -> unicode table), UTF-8 helpers and the Qwen2 pre-tokenizer
// split, written as a hand-rolled matcher of the regex's seven alternatives (tried in order at
// each position, exactly as a backtracking regex engine would resolve them).
#include "insightmap/model/tokenizer.hpp"
#include "tokenizer_internal.hpp"

#include <unicode/uchar.h>

#include <array>
#include <cstdio>

namespace insightmap::model {
namespace {

struct ByteTables {
  std::array<char32_t, 256> to_cp{};
  // Code points of the alphabet lie in [0, 0x144); -1 where a code point is not in it.
  std::array<int16_t, 0x200> to_byte{};
  ByteTables() {
    to_byte.fill(-1);
    // Printable ranges keep their own code point: '!'..'~', '¡'..'¬', '®'..'ÿ'.
    auto printable = [](int b) {
      return (b >= 0x21 && b <= 0x7E) || (b >= 0xA1 && b <= 0xAC) || (b >= 0xAE && b <= 0xFF);
    };
    int next = 0;
    for (int b = 0; b < 256; ++b) {
      char32_t cp = printable(b) ? static_cast<char32_t>(b) : static_cast<char32_t>(256 + next++);
      to_cp[b] = cp;
      to_byte[cp] = static_cast<int16_t>(b);
    }
  }
};

const ByteTables& tables() {
  static const ByteTables t;
  return t;
}

// Character classes the regex needs, one bit each.
enum : uint8_t { kLetter = 1, kNumber = 2, kSpace = 4, kCrLf = 8 };

uint8_t classify(char32_t c) {
  if (c < 0x80) {  // fast path: ASCII
    if ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z')) return kLetter;
    if (c >= '0' && c <= '9') return kNumber;
    if (c == '\r' || c == '\n') return kSpace | kCrLf;
    if (c == ' ' || (c >= 0x09 && c <= 0x0D)) return kSpace;
    return 0;
  }
  const auto mask = U_GET_GC_MASK(static_cast<UChar32>(c));
  uint8_t cls = 0;
  if (mask & U_GC_L_MASK) cls |= kLetter;
  if (mask & U_GC_N_MASK) cls |= kNumber;
  if (u_isUWhiteSpace(static_cast<UChar32>(c))) cls |= kSpace;
  return cls;
}

}  // namespace

char32_t byte_to_unicode(uint8_t b) { return tables().to_cp[b]; }

std::string bytes_to_unicode_string(std::string_view bytes) {
  std::string out;
  out.reserve(bytes.size() * 2);
  for (unsigned char b : bytes) detail::append_utf8(out, tables().to_cp[b]);
  return out;
}

std::string unicode_string_to_bytes(std::string_view mapped) {
  std::string out;
  size_t i = 0;
  while (i < mapped.size()) {
    size_t at = i;
    char32_t cp = detail::next_code_point(mapped, i);
    if (cp >= tables().to_byte.size() || tables().to_byte[cp] < 0) {
      char buf[16];
      std::snprintf(buf, sizeof buf, "U+%04X", static_cast<unsigned>(cp));
      throw TokenizerError("character " + std::string(buf) + " at byte " + std::to_string(at) +
                           " of '" + std::string(mapped) + "' is not in the byte-level alphabet");
    }
    out.push_back(static_cast<char>(tables().to_byte[cp]));
  }
  return out;
}

namespace detail {

void append_utf8(std::string& out, char32_t cp) {
  if (cp < 0x80) {
    out.push_back(static_cast<char>(cp));
  } else if (cp < 0x800) {
    out.push_back(static_cast<char>(0xC0 | (cp >> 6)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  } else if (cp < 0x10000) {
    out.push_back(static_cast<char>(0xE0 | (cp >> 12)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  } else {
    out.push_back(static_cast<char>(0xF0 | (cp >> 18)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  }
}

char32_t next_code_point(std::string_view s, size_t& i) {
  const size_t start = i;
  auto bad = [&]() -> TokenizerError {
    return TokenizerError("invalid UTF-8 at byte offset " + std::to_string(start));
  };
  const auto b0 = static_cast<unsigned char>(s[i]);
  if (b0 < 0x80) {
    ++i;
    return b0;
  }
  int len;
  char32_t cp;
  if ((b0 & 0xE0) == 0xC0) {
    len = 2;
    cp = b0 & 0x1F;
  } else if ((b0 & 0xF0) == 0xE0) {
    len = 3;
    cp = b0 & 0x0F;
  } else if ((b0 & 0xF8) == 0xF0) {
    len = 4;
    cp = b0 & 0x07;
  } else {
    throw bad();
  }
  if (i + len > s.size()) throw bad();
  for (int k = 1; k < len; ++k) {
    const auto b = static_cast<unsigned char>(s[i + k]);
    if ((b & 0xC0) != 0x80) throw bad();
    cp = (cp << 6) | (b & 0x3F);
  }
  // Overlong forms, surrogates and values past U+10FFFF are not valid UTF-8.
  static constexpr char32_t kMin[5] = {0, 0, 0x80, 0x800, 0x10000};
  if (cp < kMin[len] || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) throw bad();
  i += len;
  return cp;
}

}  // namespace detail

std::optional<std::size_t> invalid_utf8_offset(std::string_view text) {
  for (std::size_t i = 0; i < text.size();) {
    const std::size_t at = i;
    try {
      detail::next_code_point(text, i);
    } catch (const TokenizerError&) {
      return at;
    }
  }
  return std::nullopt;
}

std::vector<std::string_view> qwen2_pretokenize(std::string_view text) {
  // Decode once: code points' classes and byte offsets (off[n] == text.size()).
  std::vector<char32_t> cp;
  std::vector<uint8_t> cls;
  std::vector<size_t> off;
  cp.reserve(text.size());
  cls.reserve(text.size());
  off.reserve(text.size() + 1);
  for (size_t i = 0; i < text.size();) {
    off.push_back(i);
    const char32_t c = detail::next_code_point(text, i);
    cp.push_back(c);
    cls.push_back(classify(c));
  }
  const size_t n = cp.size();
  off.push_back(text.size());

  auto is = [&](size_t j, uint8_t bit) { return j < n && (cls[j] & bit) != 0; };
  // [^\s\p{L}\p{N}]
  auto is_punct = [&](size_t j) { return j < n && (cls[j] & (kLetter | kNumber | kSpace)) == 0; };
  auto lower = [&](size_t j) -> char32_t {
    if (j >= n) return 0;
    char32_t c = cp[j];
    return (c >= 'A' && c <= 'Z') ? c + 32 : c;
  };

  std::vector<std::string_view> pieces;
  size_t i = 0;
  while (i < n) {
    size_t end = i;  // exclusive end of the match, in code points
    // 1. (?i:'s|'t|'re|'ve|'m|'ll|'d)
    if (cp[i] == '\'') {
      const char32_t a = lower(i + 1), b = lower(i + 2);
      if (a == 's' || a == 't' || a == 'm' || a == 'd') {
        end = i + 2;
      } else if ((a == 'r' && b == 'e') || (a == 'v' && b == 'e') || (a == 'l' && b == 'l')) {
        end = i + 3;
      }
    }
    // 2. [^\r\n\p{L}\p{N}]?\p{L}+
    if (end == i) {
      size_t start = n;  // first letter
      if (is(i, kLetter)) {
        start = i;
      } else if (!is(i, kCrLf) && !is(i, kNumber) && is(i + 1, kLetter)) {
        start = i + 1;
      }
      if (start < n) {
        end = start;
        while (is(end, kLetter)) ++end;
      }
    }
    // 3. \p{N}  (one digit per piece)
    if (end == i && is(i, kNumber)) end = i + 1;
    // 4. ' '?[^\s\p{L}\p{N}]+[\r\n]*
    if (end == i) {
      size_t start = n;
      if (cp[i] == ' ' && is_punct(i + 1)) {
        start = i + 1;
      } else if (is_punct(i)) {
        start = i;
      }
      if (start < n) {
        end = start;
        while (is_punct(end)) ++end;
        while (is(end, kCrLf)) ++end;
      }
    }
    if (end == i && is(i, kSpace)) {
      size_t run = i;
      while (is(run, kSpace)) ++run;
      // 5. \s*[\r\n]+ : the greedy \s* backs off to the last CR/LF of the run.
      for (size_t k = run; k > i; --k) {
        if (is(k - 1, kCrLf)) {
          end = k;
          break;
        }
      }
      if (end == i) {
        if (run == n) {
          end = run;  // 6. \s+(?!\S) at the end of the text
        } else if (run - i >= 2) {
          end = run - 1;  // 6. leave the last space to prefix the next word
        } else {
          end = run;  // 7. \s+
        }
      }
    }
    if (end == i) end = i + 1;  // unreachable by construction: every class is covered above
    pieces.emplace_back(text.substr(off[i], off[end] - off[i]));
    i = end;
  }
  return pieces;
}

}  // namespace insightmap::model
