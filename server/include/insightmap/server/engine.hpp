// The model behind the scheduler. Exactly one thread (the scheduler's) calls an Engine; nothing in
// it needs to be thread-safe. The real implementation (bagel_engine.hpp) lays out contexts with the
// tasks code and runs the BAGEL backbone with a KV cache per sequence; tests supply their own.
//
// Life of a sequence: start() -> prefill() until prefill_remaining() == 0 -> decode() until
// finished() -> finish() (parses the text; runs the flow when the request wants a map).
#pragma once

#include "insightmap/server/model_request.hpp"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace insightmap::server {

struct ModelSummary {
  std::string checkpoint;       // directory it was loaded from
  std::string name;
  int hidden_size = 0, num_layers = 0, vocab_size = 0;
  std::uint64_t num_parameters = 0;
  bool trained = false;         // false: randomly initialised weights
};

// KV state of a cacheable prefix (scene views + scene map), computed once and shared read-only.
class PrefixState {
 public:
  virtual ~PrefixState() = default;
  virtual std::size_t tokens() const = 0;
};

class Sequence {
 public:
  virtual ~Sequence() = default;
  virtual std::size_t context_tokens() const = 0;     // total tokens of the laid-out context
  virtual std::size_t cached_tokens() const = 0;      // of those, taken from a PrefixState
  virtual std::size_t prefill_remaining() const = 0;  // still to prefill
  virtual std::size_t decoded_tokens() const = 0;
  virtual bool finished() const = 0;                  // decode hit the end token or the limit
};

class Engine {
 public:
  virtual ~Engine() = default;
  virtual ModelSummary summary() const = 0;

  // Key of the request's cacheable prefix (identical for every question on one scene), or 0 when
  // the request has none worth caching. Cheap: no model work.
  virtual std::uint64_t prefix_key(const ModelRequest& request) const = 0;
  // Computes the prefix KV of `request`'s context (its tokens count as prefill tokens).
  virtual std::shared_ptr<const PrefixState> build_prefix(const ModelRequest& request) = 0;

  // Lays out the context and makes a sequence. With `prefix`, the sequence starts from a copy of
  // that KV state and only the rest is prefilled; without, the whole context is. Throws
  // std::invalid_argument when the request cannot be laid out (the reply is INVALID_ARGUMENT).
  virtual std::unique_ptr<Sequence> start(const ModelRequest& request, std::shared_ptr<const PrefixState> prefix,
                                          int max_new_tokens) = 0;
  // Prefills whole segments of `seq`, at least one and no more than `budget` tokens unless one
  // segment alone is larger. Returns the tokens prefilled.
  virtual std::size_t prefill(Sequence& seq, std::size_t budget) = 0;
  // One decode step (one token) for each sequence; all have prefill_remaining() == 0 and are not
  // finished(). Batched: one forward for the lot.
  virtual void decode(const std::vector<Sequence*>& batch) = 0;
  // Parses the generated text with the tasks parsers; runs the map flow when request.want_map.
  virtual ModelResult finish(Sequence& seq, const ModelRequest& request) = 0;
  // Threads (n >= 1) the following calls may use (the BAGEL engine: its OpenMP team on the calling
  // thread). The scheduler sets SchedulerConfig::model_threads for steps with interactive work and
  // batch_threads for the others. Engines without threads ignore it.
  virtual void set_threads(int n) { (void)n; }
};

}  // namespace insightmap::server
