// The decoder's primitive layers, each a forward/backward pair side by side (llm.c style).
// Activations are row-major (T, C) float32 matrices: one row per token. Forward functions write
// their output and save exactly what the backward needs; backward functions ACCUMULATE (+=) into
// the parameter gradients and into the input gradient (so a residual branch adds onto the skip).
// Linear weights are [out, in] as in PyTorch: y = x W^T + b.
#pragma once

#include "insightmap/model/tensor.hpp"

#include <cstdint>
#include <vector>

namespace insightmap::model {

using MatRef = Eigen::Ref<Mat>;
using CMatRef = Eigen::Ref<const Mat>;
// Attention mask: allowed(q, k) != 0 means query row q may attend to key column k.
using BoolMat = Eigen::Matrix<uint8_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

namespace ops {

// Which kernels this process runs: "avx512" (the project's own matrix product and element-wise
// kernels, chosen at run time where the CPU has AVX-512) or "blas" (OpenBLAS products and portable
// element-wise code; also forced by INSIGHTMAP_KERNELS=portable in the environment).
const char* gemm_path();

// ---- linear: y (T, out) = x (T, in) W^T (+ b) -------------------------------------------------
void linear_forward(MatRef y, const CMatRef& x, const CMatRef& W, const float* b);
// dW += dy^T x, db += colsum(dy) (db may be null: no bias).
void linear_backward_weights(MatRef dW, float* db, const CMatRef& dy, const CMatRef& x);
// dx += dy W.
void linear_backward_input(MatRef dx, const CMatRef& dy, const CMatRef& W);

// ---- RMSNorm over each row: y = w * x / sqrt(mean(x^2) + eps) ----------------------------------
// rstd (T) receives 1/sqrt(mean(x^2)+eps) per row. The per-head q/k norm is this on the (T*heads,
// head_dim) view of a contiguous (T, heads*head_dim) matrix.
void rmsnorm_forward(MatRef y, float* rstd, const CMatRef& x, const float* w, float eps);
// dx += d/dx, dw += sum_rows dy * x * rstd.
void rmsnorm_backward(MatRef dx, float* dw, const CMatRef& dy, const CMatRef& x, const float* w,
                      const float* rstd);

// ---- RoPE (Qwen2: non-interleaved halves) ------------------------------------------------------
// cos/sin tables (T, head_dim/2) for the tokens' position ids; inv_freq and angles in float32
// exactly as the reference (README 5.3): inv_freq[i] = 1 / theta^(2i/d), angle = pos * inv_freq.
struct RopeTable {
  Mat cos, sin;
};
RopeTable rope_table(const std::vector<int>& positions, int head_dim, float theta);
// Rotates every head of x (n, heads*head_dim) in place; row i of x uses row row0 + i of the table.
void rope_forward(MatRef x, const RopeTable& t, int heads, int head_dim, Eigen::Index row0 = 0);
// Inverse rotation of the gradient in place (the rotation is orthogonal: dx = R^T dy).
void rope_backward(MatRef dx, const RopeTable& t, int heads, int head_dim, Eigen::Index row0 = 0);

// ---- SwiGLU: h = silu(g) * u --------------------------------------------------------------------
void swiglu_forward(MatRef h, const CMatRef& g, const CMatRef& u);
// dg = dh * u * silu'(g), du = dh * silu(g)   (overwrites dg, du)
void swiglu_backward(MatRef dg, MatRef du, const CMatRef& dh, const CMatRef& g, const CMatRef& u);

// ---- joint attention with GQA over an arbitrary mask -------------------------------------------
// q (Tq, NH*hd), k/v (Tk, NKV*hd); query head j uses KV head j / (NH/NKV). allowed (Tq, Tk): every
// query row must allow at least one key. o (Tq, NH*hd) = concat_j softmax(q_j k^T / sqrt(hd)) v.
// P (NH*Tq, Tk) saves the probabilities for the backward (may be null at inference).
struct AttnShape {
  int heads = 0, kv_heads = 0, head_dim = 0;
};
void attention_forward(MatRef o, float* P, const CMatRef& q, const CMatRef& k, const CMatRef& v,
                       const BoolMat& allowed, const AttnShape& s);
// dq (overwritten), dk/dv (overwritten) from do, the saved probabilities and the forward's mask.
// Both directions skip, per block of 48 query rows, the keys outside the span the block allows (a
// causal split costs about half of a full one).
void attention_backward(MatRef dq, MatRef dk, MatRef dv, const CMatRef& dout, const float* P,
                        const CMatRef& q, const CMatRef& k, const CMatRef& v, const BoolMat& allowed,
                        const AttnShape& s);

// ---- losses -------------------------------------------------------------------------------------
// Per-row cross entropy (natural log) of logits (N, V) against labels; returns ce (N). probs (N, V)
// receives softmax(logits) for the backward.
std::vector<float> cross_entropy_forward(Mat& probs, const CMatRef& logits, const std::vector<int>& labels);
// dlogits = coef_i * (probs - onehot(label_i)) (overwritten).
void cross_entropy_backward(MatRef dlogits, const CMatRef& probs, const std::vector<int>& labels,
                            const std::vector<float>& coef);
// Per-row mean squared error over the columns: mse_i = mean_c (pred - target)^2.
std::vector<float> mse_forward(const CMatRef& pred, const CMatRef& target);
// dpred = coef_i * 2 (pred - target) / C (overwritten).
void mse_backward(MatRef dpred, const CMatRef& pred, const CMatRef& target, const std::vector<float>& coef);

}  // namespace ops
}  // namespace insightmap::model
