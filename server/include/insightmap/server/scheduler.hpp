// The scheduler: the ONE thread that owns the model (Engine). Endpoints build native Jobs and
// submit() them; the scheduler loop admits them into slots, forms batches and posts results.
//
// Request states (docs/server.md has the diagram):
//   QUEUED --admit--> PREFILL --last chunk--> DECODE --end token / limit--> FINISH (flow) --> DONE
//   QUEUED --> REJECTED (never: submit() refuses instead), EXPIRED, SUPERSEDED, CANCELLED
//   PREFILL/DECODE --> EXPIRED, SUPERSEDED, CANCELLED, INTERNAL; admit --> INVALID (layout error)
// Every accepted Job's on_done is called exactly once, on the scheduler thread (or in stop()).
//
// One step = continuous batching under a token budget: every sequence in DECODE contributes one
// token (one batched decode forward), then sequences in PREFILL take whole context segments,
// interactive before batch, until the budget is spent. Batch work yields to interactive work
// (SchedulerConfig::batch_threads / batch_max_wait_ms). Cacheable prefixes (a scene's views + map)
// are computed once per (engine generation, prefix key) and shared by every sequence that has it.
#pragma once

#include "insightmap/server/engine.hpp"
#include "insightmap/server/metrics.hpp"
#include "insightmap/server/model_request.hpp"

#include <condition_variable>
#include <deque>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <unordered_map>

namespace insightmap::server {

struct SchedulerConfig {
  std::size_t max_queue = 64;       // per priority class; a full class rejects (REJECTED)
  std::size_t max_active = 8;       // sequences in PREFILL/DECODE at once (slots)
  std::size_t token_budget = 512;   // tokens per step (decode tokens + prefill tokens)
  int max_new_tokens = 48;          // decode limit per request
  bool prefix_cache = true;         // off: every request prefills its scene prefix itself
  std::size_t prefix_cache_entries = 32;
  std::uint32_t retry_after_ms = 250;  // hint in REJECTED replies
  // Model threads of a step that holds interactive work (Engine::set_threads). One by default:
  // on the 2-core reference machine a second thread cut a lone robot's prefill only from 11.7 to
  // 9.4 ms and, competing with the endpoints' frame fusion, lowered 8-robot throughput from 37 to
  // 31 req/s (docs/benchmark.md). Raise it on machines with cores to spare.
  int model_threads = 1;
  // Isolation of robots from batch work. While an interactive sequence is running, batch
  // sequences sit out the steps, except one that has waited batch_max_wait_ms since its last
  // step (so batch work slows under robot load but never starves). A step holding only batch work
  // runs on batch_threads model threads (<= model_threads), so with more than one model thread a
  // core stays free for the robots' frame fusion and transport. One slot of max_active (when it is
  // > 1) is kept for interactive work.
  int batch_threads = 1;
  int batch_max_wait_ms = 200;
  // Throws std::invalid_argument naming the bad field.
  void validate() const;
};

enum class Outcome { ok, invalid, rejected, expired, superseded, cancelled, internal };
const char* outcome_name(Outcome o);  // "ok", "invalid", ...

struct JobTimings {
  double queue_ms = 0, prefill_ms = 0, decode_ms = 0, flow_ms = 0;
  std::size_t prefill_tokens = 0, cached_tokens = 0, decode_tokens = 0, batch_size = 0;
};

struct JobResult {
  Outcome outcome = Outcome::ok;
  std::string message;   // why, for every outcome but ok
  ModelResult result;
  JobTimings timings;
};

struct Job {
  RequestKey key;
  Priority priority = Priority::batch;
  Clock::time_point received = Clock::now();   // endpoint receipt (deadlines count from here)
  Clock::time_point submitted = Clock::now();  // set by submit(): the queue stage starts here
  Clock::time_point deadline = Clock::time_point::max();
  // Latest-only: a newer Job with the same non-empty key supersedes this one (robot sessions).
  std::string latest_only_key;
  ModelRequest request;
  std::function<void(JobResult)> on_done;
};

enum class SubmitStatus { accepted, queue_full, draining };
struct SubmitResult {
  SubmitStatus status = SubmitStatus::accepted;
  std::uint32_t retry_after_ms = 0;
  std::string reason;  // queue_full: "batch queue is full (64/64)"; draining: "server is draining"
};

struct SchedulerStats {
  std::size_t queued[kNumPriorities] = {0, 0};
  std::size_t capacity = 0;
  std::size_t active = 0;
  std::uint64_t prefill_tokens = 0;        // tokens run through prefill (prefix builds included)
  std::uint64_t cached_prefix_tokens = 0;  // tokens taken from a cached prefix instead
  std::uint64_t decode_tokens = 0;
  std::uint64_t prefix_builds = 0;
  std::uint64_t steps = 0;
  std::size_t max_batch = 0;
  double tokens_per_second = 0;            // model tokens per second of wall time, last 10 s
  std::uint64_t engine_generation = 0;     // bumps on every reload
  std::size_t latest_only_keys = 0;        // sessions with a latest-only job queued or running
};

class Scheduler {
 public:
  Scheduler(std::unique_ptr<Engine> engine, const SchedulerConfig& config, Metrics& metrics);
  ~Scheduler();  // stop()
  Scheduler(const Scheduler&) = delete;
  Scheduler& operator=(const Scheduler&) = delete;

  void start();
  // accepted: on_done will be called. queue_full: the endpoint answers REJECTED with
  // retry_after_ms; draining: REJECTED too. A newer latest-only job supersedes the queued or
  // running one of the same key (that one's on_done gets SUPERSEDED).
  SubmitResult submit(Job job);
  // Cancels a queued or running job (its on_done gets CANCELLED). false when it is not known
  // (finished already, or never submitted).
  bool cancel(const RequestKey& key);
  // Reload: stops admitting, lets running sequences finish, then calls make() on the scheduler
  // thread and swaps engines; the prefix cache is cleared. done("") on success, done(reason) when
  // make() threw (the old engine keeps serving).
  void reload(std::function<std::unique_ptr<Engine>()> make, std::function<void(const std::string&)> done);
  // Stops accepting, finishes (or expires) everything queued and running, then returns true; or
  // returns false after `timeout` with work left (stop() then answers it REJECTED "server stopping").
  bool drain(std::chrono::milliseconds timeout = std::chrono::milliseconds::max());
  // Stops the loop; jobs still queued or running get REJECTED ("server stopping").
  void stop();

  SchedulerStats stats() const;
  ModelSummary model() const;
  const SchedulerConfig& config() const { return config_; }

 private:
  struct Active {
    Job job;
    std::unique_ptr<Sequence> seq;
    JobTimings timings;
    std::uint64_t order = 0;
    Clock::time_point last_step;  // admission, then every step it took part in
  };
  void loop();
  void complete(Job& job, Outcome outcome, std::string message, JobTimings timings, ModelResult result = {});
  bool admit(Job job);
  void step();
  void use_threads(bool interactive);
  void finish_ready();
  void sweep_active();
  void update_gauges();

  SchedulerConfig config_;
  Metrics& metrics_;
  std::unique_ptr<Engine> engine_;  // touched by the scheduler thread only (after start)

  mutable std::mutex mutex_;
  std::condition_variable cv_, idle_cv_;
  std::deque<Job> queue_[kNumPriorities];
  std::set<std::string> cancel_requests_;                     // RequestKey::str()
  std::unordered_map<std::string, std::string> newest_;       // latest_only_key -> newest key str
  // With mutex_ held: the job (key str k) leaves the scheduler; a session's newest_ entry goes with
  // its newest job, so the map holds only sessions with work in flight.
  void forget_locked(const std::string& k, const std::string& latest_only_key);
  std::set<std::string> known_;                               // queued or running keys
  bool stop_ = false, draining_ = false, started_ = false;
  std::function<std::unique_ptr<Engine>()> reload_make_;
  std::function<void(const std::string&)> reload_done_;
  ModelSummary model_;
  SchedulerStats stats_;
  std::deque<std::pair<Clock::time_point, std::size_t>> token_window_;

  std::list<Active> active_;  // scheduler thread only
  std::uint64_t next_order_ = 0;
  int threads_ = -1;  // what the engine was last told (-1: nothing yet)
  // prefix key -> state, in use order (front = most recent); scheduler thread only.
  std::list<std::pair<std::uint64_t, std::shared_ptr<const PrefixState>>> prefix_cache_;
  std::thread thread_;
};

}  // namespace insightmap::server
