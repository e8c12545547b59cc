#pragma once
// Integer fields of untrusted JSON, checked before conversion: nlohmann's get<int>() of 1e300 is a
// static_cast out of range (undefined behaviour), of 2.5 silently 2, and of -1 for an unsigned
// field a huge number. Each reader names the field in its own error type; this only decides.
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdint>
#include <limits>
#include <type_traits>

namespace insightmap::foundation {

// Whether `v` becomes an integer T unchanged: an integer within T's range, or a float that is a
// whole number within it. True for a non-number, whose get<T>() reports the wrong type itself.
template <typename T>
bool fits_integer(const nlohmann::json& v) {
  static_assert(std::is_integral_v<T> && !std::is_same_v<T, bool>);
  using L = std::numeric_limits<T>;
  if (v.is_number_unsigned()) return v.get<std::uint64_t>() <= static_cast<std::uint64_t>(L::max());
  if (v.is_number_integer()) {
    const std::int64_t i = v.get<std::int64_t>();
    return i >= 0 ? static_cast<std::uint64_t>(i) <= static_cast<std::uint64_t>(L::max())
                  : (std::is_signed_v<T> && i >= static_cast<std::int64_t>(L::min()));
  }
  if (v.is_number_float()) {
    const double d = v.get<double>();  // 2^digits is exact; L::max() as a double may round up to it
    return d == std::floor(d) && d >= static_cast<double>(L::min()) && d < std::ldexp(1.0, L::digits);
  }
  return true;
}

}  // namespace insightmap::foundation
