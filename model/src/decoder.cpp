#include "insightmap/model/decoder.hpp"

#include "packed_weights.hpp"
#include "vision_gemm.hpp"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace insightmap::model {

namespace {

const char* kPrefix = "language_model.model.";

// A contiguous row range of one expert.
struct Rows {
  Eigen::Index r0, n;
  int e;
};
inline std::vector<Rows> expert_rows(Eigen::Index T, Eigen::Index n_und) {
  std::vector<Rows> r;
  if (n_und > 0) r.push_back({0, n_und, kUnd});
  if (T - n_und > 0) r.push_back({n_und, T - n_und, kGen});
  return r;
}

// Cuts the rows into `parts` contiguous runs of (nearly) equal length, at least 32 rows each, and
// each run at the expert boundary: task list t (one per thread of a parallel region with a static
// schedule) then does the same number of rows of the same GEMMs, whichever expert they belong to.
inline std::vector<std::vector<Rows>> row_tasks(const std::vector<Rows>& rs, int parts) {
  Eigen::Index T = 0;
  for (const Rows& r : rs) T = std::max(T, r.r0 + r.n);
  const int n = static_cast<int>(std::max<Eigen::Index>(1, std::min<Eigen::Index>(parts, T / 32)));
  std::vector<std::vector<Rows>> out(static_cast<size_t>(n));
  for (int t = 0; t < n; ++t) {
    const Eigen::Index a = T * t / n, b = T * (t + 1) / n;
    for (const Rows& r : rs) {
      const Eigen::Index lo = std::max(a, r.r0), hi = std::min(b, r.r0 + r.n);
      if (hi > lo) out[static_cast<size_t>(t)].push_back({lo, hi - lo, r.e});
    }
  }
  return out;
}

template <class M>
auto blk(M& m, const Rows& r) {
  return m.middleRows(r.r0, r.n);
}

const float* bias(const ParamStore& ps, ParamId id) { return ps.value(id); }

// Runs f(t, rows) for every row run of task list t, one task list per thread (static schedule).
// t indexes per-task scratch: each task list runs on one thread. A single task list runs on the
// calling thread outside any region, so that the products inside may still split over the threads
// (decoding: a product of one row is split by its weight's rows).
template <class F>
void for_row_tasks(const std::vector<std::vector<Rows>>& tasks, F&& f) {
  if (tasks.size() == 1) {
    for (const Rows& r : tasks[0]) f(0, r);
    return;
  }
#pragma omp parallel for schedule(static, 1) num_threads(static_cast<int>(tasks.size()))
  for (size_t t = 0; t < tasks.size(); ++t)
    for (const Rows& r : tasks[t]) f(static_cast<int>(t), r);
}

// Per-task partial gradients of the RMSNorm weights a row phase touches, added to the store in task
// order afterwards (the same floats for a given thread count). Frozen weights are not added.
class NormGrads {
 public:
  NormGrads(ParamStore& ps, int tasks) : ps_(ps), tasks_(tasks) {}
  void reset(std::initializer_list<ParamId> ids) {
    ids_.clear();
    size_t total = 0;
    for (ParamId id : ids) {
      ids_.push_back({id, total});
      total += ps_.info(id).size;
    }
    stride_ = total;
    buf_.assign(stride_ * static_cast<size_t>(tasks_), 0.f);
  }
  float* at(int t, ParamId id) {
    for (const auto& [i, off] : ids_)
      if (i == id) return buf_.data() + static_cast<size_t>(t) * stride_ + off;
    throw std::logic_error("decoder backward: norm weight not registered");
  }
  void reduce() {
    for (const auto& [id, off] : ids_) {
      if (!ps_.info(id).trainable) continue;
      const Eigen::Index n = static_cast<Eigen::Index>(ps_.info(id).size);
      Eigen::Map<Eigen::ArrayXf> g(ps_.grad(id), n);
      for (int t = 0; t < tasks_; ++t) g += Eigen::Map<const Eigen::ArrayXf>(buf_.data() + t * stride_ + off, n);
    }
  }

 private:
  ParamStore& ps_;
  int tasks_;
  std::vector<std::pair<ParamId, size_t>> ids_;
  size_t stride_ = 0;
  std::vector<float> buf_;
};

// dW += dy^T x and db += column sums of dy for a batch of linear layers, in one parallel region:
// thread t of n computes the same share of every product (of its output or of its input features,
// whichever is larger). Frozen weights (and biases) are skipped.
class WeightGrads {
 public:
  explicit WeightGrads(ParamStore& ps) : ps_(ps) {}
  // Rows r of dy (T x out) and x (T x in), both full-width row-major; bias < 0: none.
  template <class DY, class X>
  void add(ParamId w, ParamId bias, const DY& dy, const X& x, const Rows& r) {
    const bool tw = ps_.info(w).trainable, tb = bias >= 0 && ps_.info(bias).trainable;
    if ((!tw && !tb) || r.n == 0) return;
    jobs_.push_back({tw ? ps_.grad(w) : nullptr, tb ? ps_.grad(bias) : nullptr, dy.cols(), x.cols(), &dy(r.r0, 0),
                     &x(r.r0, 0), r.n});
    work_ += static_cast<double>(dy.cols()) * static_cast<double>(x.cols()) * static_cast<double>(r.n);
  }
  void run() {
    const int nt = std::max(
        1, std::min<int>(omp_get_max_threads(), static_cast<int>(work_ / vision::detail::kMinGemmWorkPerThread)));
#pragma omp parallel num_threads(nt) if (nt > 1)
    {
      const int t = omp_get_thread_num(), n = omp_get_num_threads();
      for (const Job& j : jobs_) {
        ConstMatMap dy(j.dy, j.n, j.out), x(j.x, j.n, j.in);
        MatMap dW(j.dW, j.out, j.in);
        // Each thread packs its share of the larger operand and all of the smaller one.
        if (j.dW && j.in > j.out) {  // by input features, in whole 32-column panels
          const Eigen::Index units = (j.in + 31) / 32;
          const Eigen::Index c0 = std::min(j.in, units * t / n * 32), c1 = std::min(j.in, units * (t + 1) / n * 32);
          if (c1 > c0)
            vision::detail::serial_gemm(dW.middleCols(c0, c1 - c0), dy.transpose(), x.middleCols(c0, c1 - c0), true);
        }
        const Eigen::Index s0 = j.out * t / n, s1 = j.out * (t + 1) / n;
        if (s1 <= s0) continue;
        if (j.dW && j.in <= j.out)
          vision::detail::serial_gemm(dW.middleRows(s0, s1 - s0), dy.middleCols(s0, s1 - s0).transpose(), x, true);
        if (j.db) Eigen::Map<RowVec>(j.db + s0, s1 - s0) += dy.middleCols(s0, s1 - s0).colwise().sum();
      }
    }
    jobs_.clear();
    work_ = 0;
  }

 private:
  struct Job {
    float *dW, *db;
    Eigen::Index out, in;
    const float *dy, *x;
    Eigen::Index n;
  };
  ParamStore& ps_;
  std::vector<Job> jobs_;
  double work_ = 0;
};

// Per-token part of a layer before attention, for rows `rs` of x: a = RMSNorm(x), q/k/v projections,
// q/k RMSNorm per head, RoPE. qp/kp keep the pre-norm projections and qr/kr the norm's rstd when
// non-null (training).
struct PreAttn {
  MatRef a, qp, kp, q, k, v;
  float *rstd1, *qr, *kr;
};

void pre_attention(const ParamStore& ps, const detail::PackedWeights& pw, const LlmConfig& c,
                   const DecoderLayerParams& P, const CMatRef& x, const std::vector<Rows>& rs, PreAttn& o,
                   const ops::RopeTable& rope, bool decoding = false) {
  const int hd = c.head_dim(), NH = c.num_attention_heads, NKV = c.num_key_value_heads;
  for_row_tasks(row_tasks(rs, omp_get_max_threads()), [&](int, const Rows& r) {
    const int e = r.e;
    ops::rmsnorm_forward(blk(o.a, r), o.rstd1 + r.r0, blk(x, r), ps.value(P.in_norm[e]), c.rms_norm_eps);
    detail::linear_forward(blk(o.qp, r), blk(o.a, r), ps, P.q_w[e], bias(ps, P.q_b[e]), &pw, decoding);
    detail::linear_forward(blk(o.kp, r), blk(o.a, r), ps, P.k_w[e], bias(ps, P.k_b[e]), &pw, decoding);
    detail::linear_forward(blk(o.v, r), blk(o.a, r), ps, P.v_w[e], bias(ps, P.v_b[e]), &pw, decoding);
    // per-head RMSNorm on the (rows*heads, hd) views
    Eigen::Map<const Mat> qpv(&o.qp(r.r0, 0), r.n * NH, hd);
    Eigen::Map<Mat> qv(&o.q(r.r0, 0), r.n * NH, hd);
    ops::rmsnorm_forward(qv, o.qr + r.r0 * NH, qpv, ps.value(P.q_norm[e]), c.rms_norm_eps);
    Eigen::Map<const Mat> kpv(&o.kp(r.r0, 0), r.n * NKV, hd);
    Eigen::Map<Mat> kv(&o.k(r.r0, 0), r.n * NKV, hd);
    ops::rmsnorm_forward(kv, o.kr + r.r0 * NKV, kpv, ps.value(P.k_norm[e]), c.rms_norm_eps);
    ops::rope_forward(blk(o.q, r), rope, NH, hd, r.r0);
    ops::rope_forward(blk(o.k, r), rope, NKV, hd, r.r0);
  });
}

// Per-token part after attention: x_mid = x + o Wo^T; b = RMSNorm(x_mid); m = swiglu(g, u);
// out = x_mid + m Wd^T.
struct PostAttn {
  MatRef x_mid, b, g, u, m, out;
  float* rstd2;
};

void post_attention(const ParamStore& ps, const detail::PackedWeights& pw, const LlmConfig& c,
                    const DecoderLayerParams& P, const CMatRef& x, const CMatRef& o, const std::vector<Rows>& rs,
                    PostAttn& s, bool decoding = false) {
  for_row_tasks(row_tasks(rs, omp_get_max_threads()), [&](int, const Rows& r) {
    const int e = r.e;
    auto xm = blk(s.x_mid, r);
    detail::linear_forward(xm, blk(o, r), ps, P.o_w[e], nullptr, &pw, decoding);
    xm += blk(x, r);
    ops::rmsnorm_forward(blk(s.b, r), s.rstd2 + r.r0, xm, ps.value(P.post_norm[e]), c.rms_norm_eps);
    detail::linear_forward(blk(s.g, r), blk(s.b, r), ps, P.gate[e], nullptr, &pw, decoding);
    detail::linear_forward(blk(s.u, r), blk(s.b, r), ps, P.up[e], nullptr, &pw, decoding);
    ops::swiglu_forward(blk(s.m, r), blk(s.g, r), blk(s.u, r));
    auto out = blk(s.out, r);
    detail::linear_forward(out, blk(s.m, r), ps, P.down[e], nullptr, &pw, decoding);
    out += xm;
  });
}

Mat apply_final_norm(const ParamStore& ps, const LlmConfig& c, const ParamId fn[2], const CMatRef& x,
                     const std::vector<Rows>& rs, float* rstd) {
  Mat h(x.rows(), x.cols());
  std::vector<float> tmp;
  if (!rstd) {
    tmp.resize(static_cast<size_t>(x.rows()));
    rstd = tmp.data();
  }
  for (const Rows& r : rs) ops::rmsnorm_forward(blk(h, r), rstd + r.r0, blk(x, r), ps.value(fn[r.e]), c.rms_norm_eps);
  return h;
}

}  // namespace

std::string MotDecoder::param_name(int layer, const std::string& module, const std::string& leaf, Expert e) {
  return std::string(kPrefix) + "layers." + std::to_string(layer) + "." + module + (e == kGen ? "_moe_gen" : "") + "." +
         leaf;
}

void MotDecoder::declare(ParamStore& ps, const LlmConfig& c) {
  cfg_ = c;
  const int64_t H = c.hidden_size, hd = c.head_dim(), QD = c.num_attention_heads * hd, KD = c.num_key_value_heads * hd,
                I = c.intermediate_size;
  layers.resize(static_cast<size_t>(c.num_hidden_layers));
  for (int l = 0; l < c.num_hidden_layers; ++l) {
    auto& P = layers[static_cast<size_t>(l)];
    for (int ei = 0; ei < 2; ++ei) {
      const Expert e = static_cast<Expert>(ei);
      const bool tr = !(e == kUnd && c.freeze_und);
      auto d = [&](const std::string& m, const std::string& leaf, const Shape& s) {
        return ps.declare(param_name(l, m, leaf, e), s, tr);
      };
      P.q_w[e] = d("self_attn.q_proj", "weight", {QD, H});
      P.q_b[e] = d("self_attn.q_proj", "bias", {QD});
      P.k_w[e] = d("self_attn.k_proj", "weight", {KD, H});
      P.k_b[e] = d("self_attn.k_proj", "bias", {KD});
      P.v_w[e] = d("self_attn.v_proj", "weight", {KD, H});
      P.v_b[e] = d("self_attn.v_proj", "bias", {KD});
      P.o_w[e] = d("self_attn.o_proj", "weight", {H, QD});
      P.q_norm[e] = d("self_attn.q_norm", "weight", {hd});
      P.k_norm[e] = d("self_attn.k_norm", "weight", {hd});
      P.gate[e] = d("mlp", "gate_proj.weight", {I, H});
      P.up[e] = d("mlp", "up_proj.weight", {I, H});
      P.down[e] = d("mlp", "down_proj.weight", {H, I});
      P.in_norm[e] = d("input_layernorm", "weight", {H});
      P.post_norm[e] = d("post_attention_layernorm", "weight", {H});
    }
  }
  linear_weights_.clear();
  for (const auto& P : layers)
    for (int e = 0; e < 2; ++e)
      for (ParamId id : {P.q_w[e], P.k_w[e], P.v_w[e], P.o_w[e], P.gate[e], P.up[e], P.down[e]})
        linear_weights_.push_back(id);
  prepared_ = linear_weights_;
  final_norm[kUnd] = ps.declare(std::string(kPrefix) + "norm.weight", {H}, !c.freeze_und);
  final_norm[kGen] = ps.declare(std::string(kPrefix) + "norm_moe_gen.weight", {H}, true);
}

void MotDecoder::plan_activations(DecoderActivations& act, int max_tokens) const {
  const auto& c = cfg_;
  const int64_t H = c.hidden_size, hd = c.head_dim(), NH = c.num_attention_heads, NKV = c.num_key_value_heads,
                QD = NH * hd, KD = NKV * hd, I = c.intermediate_size;
  act.arena = ActivationArena();
  act.layer.clear();
  auto& A = act.arena;
  for (int l = 0; l < c.num_hidden_layers; ++l) {
    const std::string p = "layer" + std::to_string(l) + ".";
    DecoderActivations::LayerSlots s{};
    s.x_in = A.add(p + "x_in (T,H)", H);
    s.a = A.add(p + "a (T,H)", H);
    s.rstd1 = A.add(p + "rstd1 (T)", 1);
    s.qp = A.add(p + "q_proj (T,NH*hd)", QD);
    s.qr = A.add(p + "q_rstd (T*NH)", NH);
    s.kp = A.add(p + "k_proj (T,NKV*hd)", KD);
    s.kr = A.add(p + "k_rstd (T*NKV)", NKV);
    s.q = A.add(p + "q (T,NH*hd)", QD);
    s.k = A.add(p + "k (T,NKV*hd)", KD);
    s.v = A.add(p + "v (T,NKV*hd)", KD);
    s.P = A.add(p + "probs (NH*T,T)", 0, NH);
    s.o = A.add(p + "attn_out (T,NH*hd)", QD);
    s.x_mid = A.add(p + "x_mid (T,H)", H);
    s.b = A.add(p + "b (T,H)", H);
    s.rstd2 = A.add(p + "rstd2 (T)", 1);
    s.g = A.add(p + "gate (T,I)", I);
    s.u = A.add(p + "up (T,I)", I);
    s.m = A.add(p + "swiglu (T,I)", I);
    act.layer.push_back(s);
  }
  act.x_out = A.add("x_out (T,H)", H);
  act.rstd_f = A.add("rstd_final (T)", 1);
  act.d_x = A.add("grad.x (T,H)", H);
  act.d_a = A.add("grad.a (T,H)", H);
  act.d_q = A.add("grad.q (T,NH*hd)", QD);
  act.d_k = A.add("grad.k (T,NKV*hd)", KD);
  act.d_v = A.add("grad.v (T,NKV*hd)", KD);
  act.d_qp = A.add("grad.q_proj (T,NH*hd)", QD);
  act.d_kp = A.add("grad.k_proj (T,NKV*hd)", KD);
  act.d_o = A.add("grad.attn_out (T,NH*hd)", QD);
  act.d_b = A.add("grad.b (T,H)", H);
  act.d_g = A.add("grad.gate (T,I)", I);
  act.d_u = A.add("grad.up (T,I)", I);
  act.d_m = A.add("grad.swiglu (T,I)", I);
  A.plan(max_tokens);
}

MotDecoder::PackSlot::PackSlot() : p_(std::make_unique<detail::PackedWeights>()) {}
MotDecoder::PackSlot::PackSlot(const PackSlot&) : PackSlot() {}
MotDecoder::PackSlot& MotDecoder::PackSlot::operator=(const PackSlot&) {
  p_ = std::make_unique<detail::PackedWeights>();
  return *this;
}
MotDecoder::PackSlot::~PackSlot() = default;

const detail::PackedWeights& MotDecoder::packed(const ParamStore& ps) const {
  packs_.get().refresh(ps, prepared_, bf16_ids_);
  return packs_.get();
}

const char* decode_weights_name(DecodeWeights w) { return w == DecodeWeights::bf16 ? "bf16" : "f32"; }

DecodeWeights parse_decode_weights(const std::string& s) {
  if (s == "f32") return DecodeWeights::f32;
  if (s == "bf16") return DecodeWeights::bf16;
  throw std::invalid_argument("decode weights '" + s + "'; valid: f32, bf16");
}

void MotDecoder::set_decode_weights(DecodeWeights w, std::vector<ParamId> extra) {
  prepared_ = linear_weights_;
  for (ParamId id : extra)
    if (std::find(prepared_.begin(), prepared_.end(), id) == prepared_.end()) prepared_.push_back(id);
  bf16_ids_.clear();
  if (w != DecodeWeights::bf16) return;
  // Decoding runs the und branch alone: its weights and the extra ones get copies.
  for (const auto& P : layers)
    for (ParamId id : {P.q_w[kUnd], P.k_w[kUnd], P.v_w[kUnd], P.o_w[kUnd], P.gate[kUnd], P.up[kUnd], P.down[kUnd]})
      bf16_ids_.push_back(id);
  bf16_ids_.insert(bf16_ids_.end(), extra.begin(), extra.end());
}

void MotDecoder::project(MatRef y, const CMatRef& x, const ParamStore& ps, ParamId w, const float* b,
                         bool decoding) const {
  const detail::PackedWeights& pw = packed(ps);
  detail::linear_forward(y, x, ps, w, b, &pw, decoding);
}

int64_t MotDecoder::weight_packs() const { return packs_.get().packs(); }

Mat MotDecoder::forward(const ParamStore& ps, const Mat& x, int n_und, const std::vector<int>& positions,
                        const BoolMat& allowed, DecoderActivations& act) const {
  const detail::PackedWeights& pw = packed(ps);
  const auto& c = cfg_;
  const Eigen::Index T = x.rows();
  const int H = c.hidden_size, hd = c.head_dim(), NH = c.num_attention_heads, NKV = c.num_key_value_heads;
  const int QD = NH * hd, KD = NKV * hd, I = c.intermediate_size;
  if (x.cols() != H)
    throw std::invalid_argument("decoder: input has " + std::to_string(x.cols()) + " columns, hidden is " +
                                std::to_string(H));
  if (static_cast<Eigen::Index>(positions.size()) != T)
    throw std::invalid_argument("decoder: " + std::to_string(positions.size()) + " positions for " + std::to_string(T) +
                                " tokens");
  if (n_und < 0 || n_und > T) throw std::invalid_argument("decoder: n_und out of range");
  if (!act.arena.planned()) plan_activations(act, static_cast<int>(T));
  auto& A = act.arena;
  A.bind(static_cast<int>(T));
  act.T = static_cast<int>(T);
  act.n_und = n_und;
  act.rope = ops::rope_table(positions, hd, c.rope_theta);
  act.mask = &allowed;
  const auto rs = expert_rows(T, n_und);
  const ops::AttnShape shape{NH, NKV, hd};
  A.mat(act.layer[0].x_in, T, H) = x;
  for (int l = 0; l < c.num_hidden_layers; ++l) {
    const auto& S = act.layer[static_cast<size_t>(l)];
    const auto& P = layers[static_cast<size_t>(l)];
    MatMap xin = A.mat(S.x_in, T, H);
    MatMap a = A.mat(S.a, T, H), qp = A.mat(S.qp, T, QD), kp = A.mat(S.kp, T, KD), q = A.mat(S.q, T, QD),
           k = A.mat(S.k, T, KD), v = A.mat(S.v, T, KD);
    PreAttn pre{a, qp, kp, q, k, v, A.data(S.rstd1), A.data(S.qr), A.data(S.kr)};
    pre_attention(ps, pw, c, P, xin, rs, pre, act.rope);
    MatMap o = A.mat(S.o, T, QD);
    ops::attention_forward(o, A.data(S.P), q, k, v, allowed, shape);
    MatMap out = (l + 1 < c.num_hidden_layers) ? A.mat(act.layer[static_cast<size_t>(l) + 1].x_in, T, H)
                                               : A.mat(act.x_out, T, H);
    PostAttn post{A.mat(S.x_mid, T, H), A.mat(S.b, T, H), A.mat(S.g, T, I), A.mat(S.u, T, I), A.mat(S.m, T, I), out,
                  A.data(S.rstd2)};
    post_attention(ps, pw, c, P, xin, o, rs, post);
  }
  return apply_final_norm(ps, c, final_norm, A.mat(act.x_out, T, H), rs, A.data(act.rstd_f));
}

Mat MotDecoder::backward(ParamStore& ps, const Mat& dh, DecoderActivations& act) const {
  const auto& c = cfg_;
  const Eigen::Index T = act.T;
  const int H = c.hidden_size, hd = c.head_dim(), NH = c.num_attention_heads, NKV = c.num_key_value_heads;
  const int QD = NH * hd, KD = NKV * hd, I = c.intermediate_size;
  if (dh.rows() != T || dh.cols() != H) throw std::invalid_argument("decoder backward: dh has the wrong shape");
  auto& A = act.arena;
  A.bind(static_cast<int>(T));
  const auto rs = expert_rows(T, act.n_und);
  const auto tasks = row_tasks(rs, omp_get_max_threads());
  const ops::AttnShape shape{NH, NKV, hd};
  NormGrads norms(ps, static_cast<int>(tasks.size()));
  WeightGrads wg(ps);

  MatMap dx = A.mat(act.d_x, T, H);
  MatMap da = A.mat(act.d_a, T, H), dq = A.mat(act.d_q, T, QD), dk = A.mat(act.d_k, T, KD), dv = A.mat(act.d_v, T, KD),
         dqp = A.mat(act.d_qp, T, QD), dkp = A.mat(act.d_kp, T, KD), d_o = A.mat(act.d_o, T, QD),
         db = A.mat(act.d_b, T, H), dg = A.mat(act.d_g, T, I), du = A.mat(act.d_u, T, I), dm = A.mat(act.d_m, T, I);
  // The RMSNorm backward that ends each layer (its input norm; the final norm before the first
  // layer) is done by the next row phase, on the rows it owns: dx += RMSNorm'(dy).
  struct Pending {
    const float *dy, *x, *rstd;
    const ParamId* w;
  };
  Pending pend{dh.data(), A.data(act.x_out), A.data(act.rstd_f), final_norm};
  auto apply_pending = [&](int t, const Rows& r) {
    const ConstMatMap dy(pend.dy + r.r0 * H, r.n, H), x(pend.x + r.r0 * H, r.n, H);
    ops::rmsnorm_backward(blk(dx, r), norms.at(t, pend.w[r.e]), dy, x, ps.value(pend.w[r.e]), pend.rstd + r.r0);
  };
  bool first = true;
  for (int l = c.num_hidden_layers - 1; l >= 0; --l) {
    const auto& S = act.layer[static_cast<size_t>(l)];
    const auto& P = layers[static_cast<size_t>(l)];
    MatMap a = A.mat(S.a, T, H), qp = A.mat(S.qp, T, QD), kp = A.mat(S.kp, T, KD), q = A.mat(S.q, T, QD),
           k = A.mat(S.k, T, KD), v = A.mat(S.v, T, KD), o = A.mat(S.o, T, QD), x_mid = A.mat(S.x_mid, T, H),
           b = A.mat(S.b, T, H), g = A.mat(S.g, T, I), u = A.mat(S.u, T, I), m = A.mat(S.m, T, I);
    // Rows: dx becomes d out; MLP branch out = x_mid + down(swiglu(gate(b), up(b))) back to db.
    norms.reset({pend.w[kUnd], pend.w[kGen]});
    for_row_tasks(tasks, [&](int t, const Rows& r) {
      const int e = r.e;
      if (first) blk(dx, r).setZero();
      apply_pending(t, r);
      vision::detail::serial_gemm(blk(dm, r), blk(dx, r), ps.mat(P.down[e]), false);
      ops::swiglu_backward(blk(dg, r), blk(du, r), blk(dm, r), blk(g, r), blk(u, r));
      vision::detail::serial_gemm(blk(db, r), blk(dg, r), ps.mat(P.gate[e]), false);
      vision::detail::serial_gemm(blk(db, r), blk(du, r), ps.mat(P.up[e]), true);
    });
    first = false;
    norms.reduce();
    for (const Rows& r : rs) {
      wg.add(P.down[r.e], -1, dx, m, r);
      wg.add(P.gate[r.e], -1, dg, b, r);
      wg.add(P.up[r.e], -1, du, b, r);
    }
    wg.run();
    // Rows: dx becomes d x_mid (the post-attention norm), then d o = dx Wo.
    norms.reset({P.post_norm[kUnd], P.post_norm[kGen]});
    for_row_tasks(tasks, [&](int t, const Rows& r) {
      const int e = r.e;
      ops::rmsnorm_backward(blk(dx, r), norms.at(t, P.post_norm[e]), blk(db, r), blk(x_mid, r),
                            ps.value(P.post_norm[e]), A.data(S.rstd2) + r.r0);
      vision::detail::serial_gemm(blk(d_o, r), blk(dx, r), ps.mat(P.o_w[e]), false);
    });
    norms.reduce();
    ops::attention_backward(dq, dk, dv, d_o, A.data(S.P), q, k, v, *act.mask, shape);
    // Rows: RoPE and the per-head q/k norms back to the projections, then da.
    norms.reset({P.q_norm[kUnd], P.q_norm[kGen], P.k_norm[kUnd], P.k_norm[kGen]});
    for_row_tasks(tasks, [&](int t, const Rows& r) {
      const int e = r.e;
      ops::rope_backward(blk(dq, r), act.rope, NH, hd, r.r0);
      ops::rope_backward(blk(dk, r), act.rope, NKV, hd, r.r0);
      blk(dqp, r).setZero();
      blk(dkp, r).setZero();
      Eigen::Map<Mat> dqpv(&dqp(r.r0, 0), r.n * NH, hd), dkpv(&dkp(r.r0, 0), r.n * NKV, hd);
      Eigen::Map<const Mat> dqv(&dq(r.r0, 0), r.n * NH, hd), dkv(&dk(r.r0, 0), r.n * NKV, hd);
      Eigen::Map<const Mat> qpv(&qp(r.r0, 0), r.n * NH, hd), kpv(&kp(r.r0, 0), r.n * NKV, hd);
      ops::rmsnorm_backward(dqpv, norms.at(t, P.q_norm[e]), dqv, qpv, ps.value(P.q_norm[e]), A.data(S.qr) + r.r0 * NH);
      ops::rmsnorm_backward(dkpv, norms.at(t, P.k_norm[e]), dkv, kpv, ps.value(P.k_norm[e]), A.data(S.kr) + r.r0 * NKV);
      vision::detail::serial_gemm(blk(da, r), blk(dqp, r), ps.mat(P.q_w[e]), false);
      vision::detail::serial_gemm(blk(da, r), blk(dkp, r), ps.mat(P.k_w[e]), true);
      vision::detail::serial_gemm(blk(da, r), blk(dv, r), ps.mat(P.v_w[e]), true);
    });
    norms.reduce();
    // Weights of the attention half (dx is d x_mid until the next row phase).
    for (const Rows& r : rs) {
      wg.add(P.o_w[r.e], -1, dx, o, r);
      wg.add(P.q_w[r.e], P.q_b[r.e], dqp, a, r);
      wg.add(P.k_w[r.e], P.k_b[r.e], dkp, a, r);
      wg.add(P.v_w[r.e], P.v_b[r.e], dv, a, r);
    }
    wg.run();
    pend = Pending{A.data(act.d_a), A.data(S.x_in), A.data(S.rstd1), P.in_norm};
  }
  norms.reset({pend.w[kUnd], pend.w[kGen]});
  for_row_tasks(tasks, [&](int t, const Rows& r) {
    if (first) blk(dx, r).setZero();
    apply_pending(t, r);
  });
  norms.reduce();
  return Mat(dx);
}

Mat MotDecoder::forward_cached(const ParamStore& ps, const Mat& x, int n_und, const std::vector<int>& chunk_index,
                               const std::vector<int>& positions, const BoolMat& allowed_new, KvCache& cache,
                               bool commit) const {
  const detail::PackedWeights& pw = packed(ps);
  const auto& c = cfg_;
  const Eigen::Index n = x.rows();
  const int H = c.hidden_size, hd = c.head_dim(), NH = c.num_attention_heads, NKV = c.num_key_value_heads;
  const int QD = NH * hd, KD = NKV * hd, I = c.intermediate_size;
  if (cache.layers != c.num_hidden_layers || cache.kv_dim != KD)
    throw std::invalid_argument("decoder: KV cache was made for another configuration");
  if (static_cast<Eigen::Index>(chunk_index.size()) != n || static_cast<Eigen::Index>(positions.size()) != n ||
      allowed_new.rows() != n || allowed_new.cols() != n)
    throw std::invalid_argument("decoder: chunk_index/positions/allowed_new do not match the " + std::to_string(n) +
                                " new tokens");
  const int L0 = cache.len;
  const Eigen::Index Tk = L0 + n;
  cache.ensure(static_cast<int>(Tk));
  const auto rs = expert_rows(n, n_und);
  const ops::AttnShape shape{NH, NKV, hd};
  const ops::RopeTable rope = ops::rope_table(positions, hd, c.rope_theta);
  BoolMat allowed(n, Tk);
  allowed.leftCols(L0).setOnes();
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j) allowed(i, L0 + j) = allowed_new(chunk_index[static_cast<size_t>(i)], j);
  Mat cur = x, nxt(n, H);
  Mat a(n, H), qp(n, QD), kp(n, KD), q(n, QD), k(n, KD), v(n, KD), o(n, QD);
  Mat xm(n, H), b(n, H), g(n, I), u(n, I), m(n, I);
  std::vector<float> r1(static_cast<size_t>(n)), qr(static_cast<size_t>(n * NH)), kr(static_cast<size_t>(n * NKV)),
      r2(static_cast<size_t>(n));
  for (int l = 0; l < c.num_hidden_layers; ++l) {
    const auto& P = layers[static_cast<size_t>(l)];
    PreAttn pre{a, qp, kp, q, k, v, r1.data(), qr.data(), kr.data()};
    pre_attention(ps, pw, c, P, cur, rs, pre, rope);
    Mat& K = cache.k[static_cast<size_t>(l)];
    Mat& V = cache.v[static_cast<size_t>(l)];
    for (Eigen::Index i = 0; i < n; ++i) {
      K.row(L0 + chunk_index[static_cast<size_t>(i)]) = k.row(i);
      V.row(L0 + chunk_index[static_cast<size_t>(i)]) = v.row(i);
    }
    ops::attention_forward(o, nullptr, q, K.topRows(Tk), V.topRows(Tk), allowed, shape);
    PostAttn post{xm, b, g, u, m, nxt, r2.data()};
    post_attention(ps, pw, c, P, cur, o, rs, post);
    cur.swap(nxt);
  }
  if (commit) cache.len = static_cast<int>(Tk);
  return apply_final_norm(ps, c, final_norm, cur, rs, nullptr);
}

Mat MotDecoder::forward_decode_batch(const ParamStore& ps, const Mat& x, const std::vector<int>& positions,
                                     const std::vector<KvCache*>& caches) const {
  const detail::PackedWeights& pw = packed(ps);
  const auto& c = cfg_;
  const Eigen::Index B = x.rows();
  const int H = c.hidden_size, hd = c.head_dim(), NH = c.num_attention_heads, NKV = c.num_key_value_heads;
  const int QD = NH * hd, KD = NKV * hd, I = c.intermediate_size;
  if (static_cast<Eigen::Index>(caches.size()) != B || static_cast<Eigen::Index>(positions.size()) != B)
    throw std::invalid_argument("decode batch: " + std::to_string(B) + " tokens, " + std::to_string(caches.size()) +
                                " caches, " + std::to_string(positions.size()) + " positions");
  for (auto* kc : caches) {
    if (!kc || kc->layers != c.num_hidden_layers || kc->kv_dim != KD)
      throw std::invalid_argument("decode batch: a KV cache is null or made for another configuration");
    kc->ensure(kc->len + 1);
  }
  const auto rs = expert_rows(B, B);
  const ops::RopeTable rope = ops::rope_table(positions, hd, c.rope_theta);
  Mat cur = x, nxt(B, H);
  Mat a(B, H), qp(B, QD), kp(B, KD), q(B, QD), k(B, KD), v(B, KD), o(B, QD);
  Mat xm(B, H), b(B, H), g(B, I), u(B, I), m(B, I);
  std::vector<float> r1(static_cast<size_t>(B)), qr(static_cast<size_t>(B * NH)), kr(static_cast<size_t>(B * NKV)),
      r2(static_cast<size_t>(B));
  const ops::AttnShape shape{NH, NKV, hd};
  for (int l = 0; l < c.num_hidden_layers; ++l) {
    const auto& P = layers[static_cast<size_t>(l)];
    PreAttn pre{a, qp, kp, q, k, v, r1.data(), qr.data(), kr.data()};
    pre_attention(ps, pw, c, P, cur, rs, pre, rope, /*decoding=*/true);
    for (Eigen::Index bi = 0; bi < B; ++bi) {
      KvCache& kc = *caches[static_cast<size_t>(bi)];
      Mat& K = kc.k[static_cast<size_t>(l)];
      Mat& V = kc.v[static_cast<size_t>(l)];
      const Eigen::Index Tk = kc.len + 1;
      K.row(kc.len) = k.row(bi);
      V.row(kc.len) = v.row(bi);
      // one query row against this cache only (every key allowed)
      const BoolMat all = BoolMat::Ones(1, Tk);
      ops::attention_forward(o.middleRows(bi, 1), nullptr, q.middleRows(bi, 1), K.topRows(Tk), V.topRows(Tk), all,
                             shape);
    }
    PostAttn post{xm, b, g, u, m, nxt, r2.data()};
    post_attention(ps, pw, c, P, cur, o, rs, post, /*decoding=*/true);
    cur.swap(nxt);
  }
  for (auto* kc : caches) kc->len += 1;
  return apply_final_norm(ps, c, final_norm, cur, rs, nullptr);
}

}  // namespace insightmap::model
