// Dense float32 tensors as Eigen row-major matrices: a (T, C) activation is a Mat with T rows,
// C columns; a Linear weight is stored [out, in] as in PyTorch, so y = x W^T + b.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace insightmap::model {

using Mat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Vec = Eigen::VectorXf;  // column vector
using RowVec = Eigen::Matrix<float, 1, Eigen::Dynamic>;
using MatMap = Eigen::Map<Mat>;
using ConstMatMap = Eigen::Map<const Mat>;
using VecMap = Eigen::Map<Vec>;
using ConstVecMap = Eigen::Map<const Vec>;

using Shape = std::vector<int64_t>;

std::string shape_str(const Shape& s);  // "[3, 28, 28]"

// Element count. Shapes can come from files (safetensors headers, configs): throws
// std::invalid_argument on a negative dimension and std::overflow_error when the product does not
// fit in int64 (it used to wrap silently, e.g. [2^32, 2^32] -> 0).
inline int64_t numel(const Shape& s) {
  int64_t n = 1;
  for (auto d : s) {
    if (d < 0) throw std::invalid_argument("shape " + shape_str(s) + " has a negative dimension " + std::to_string(d));
    if (__builtin_mul_overflow(n, d, &n))
      throw std::overflow_error("shape " + shape_str(s) + ": element count overflows int64");
  }
  return n;
}

}  // namespace insightmap::model
