#include "insightmap/server/scheduler.hpp"

#include "insightmap/server/log.hpp"

#include <algorithm>
#include <stdexcept>

namespace insightmap::server {

namespace {
double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}
const char* queue_name(int p) { return p == 0 ? "interactive" : "batch"; }
}  // namespace

const char* task_name(Task t) {
  switch (t) {
    case Task::nav: return "nav";
    case Task::qa: return "qa";
    case Task::sqa: return "sqa";
    case Task::ground: return "ground";
    case Task::imagine: return "imagine";
  }
  return "?";
}

const char* outcome_name(Outcome o) {
  switch (o) {
    case Outcome::ok: return "ok";
    case Outcome::invalid: return "invalid";
    case Outcome::rejected: return "rejected";
    case Outcome::expired: return "expired";
    case Outcome::superseded: return "superseded";
    case Outcome::cancelled: return "cancelled";
    case Outcome::internal: return "internal";
  }
  return "?";
}

void SchedulerConfig::validate() const {
  if (max_queue < 1) throw std::invalid_argument("scheduler.max_queue must be >= 1 (got 0)");
  if (max_active < 1) throw std::invalid_argument("scheduler.max_active must be >= 1 (got 0)");
  // Every running sequence may need one decode token per step, and prefill must still progress.
  if (token_budget <= max_active)
    throw std::invalid_argument("scheduler.token_budget (" + std::to_string(token_budget) +
                                ") must exceed scheduler.max_active (" + std::to_string(max_active) + ")");
  if (max_new_tokens < 1) throw std::invalid_argument("scheduler.max_new_tokens must be >= 1");
  if (prefix_cache_entries < 1) throw std::invalid_argument("scheduler.prefix_cache_entries must be >= 1");
  if (model_threads < 1)
    throw std::invalid_argument("scheduler.model_threads must be >= 1 (got " + std::to_string(model_threads) + ")");
  if (batch_threads < 1 || batch_threads > model_threads)
    throw std::invalid_argument("scheduler.batch_threads must be in 1..model_threads (" + std::to_string(model_threads) +
                                "), got " + std::to_string(batch_threads));
  if (batch_max_wait_ms < 0)
    throw std::invalid_argument("scheduler.batch_max_wait_ms must be >= 0 (got " + std::to_string(batch_max_wait_ms) + ")");
}

Scheduler::Scheduler(std::unique_ptr<Engine> engine, const SchedulerConfig& config, Metrics& metrics)
    : config_(config), metrics_(metrics), engine_(std::move(engine)) {
  config_.validate();
  if (!engine_) throw std::invalid_argument("Scheduler needs an engine");
  model_ = engine_->summary();
  stats_.capacity = config_.max_queue;
}

Scheduler::~Scheduler() { stop(); }

void Scheduler::start() {
  std::lock_guard<std::mutex> lock(mutex_);
  if (started_) return;
  started_ = true;
  thread_ = std::thread([this] { loop(); });
}

SubmitResult Scheduler::submit(Job job) {
  std::vector<Job> superseded;
  SubmitResult r;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const int p = static_cast<int>(job.priority);
    if (draining_ || stop_) {
      r.status = SubmitStatus::draining;
      r.retry_after_ms = config_.retry_after_ms * 4;
      r.reason = "server is draining";
      return r;
    }
    // Latest-only first: a queued older job of the same session leaves the queue, so a robot
    // re-sending at frame rate never fills it.
    if (!job.latest_only_key.empty()) {
      newest_[job.latest_only_key] = job.key.str();
      for (auto& q : queue_) {
        for (auto it = q.begin(); it != q.end();) {
          if (it->latest_only_key == job.latest_only_key) {
            known_.erase(it->key.str());
            superseded.push_back(std::move(*it));
            it = q.erase(it);
          } else {
            ++it;
          }
        }
      }
    }
    if (queue_[p].size() >= config_.max_queue) {
      r.status = SubmitStatus::queue_full;
      r.retry_after_ms = config_.retry_after_ms;
      r.reason = std::string(queue_name(p)) + " queue is full (" + std::to_string(queue_[p].size()) + "/" +
                 std::to_string(config_.max_queue) + ")";
    } else {
      known_.insert(job.key.str());
      job.submitted = Clock::now();
      queue_[p].push_back(std::move(job));
      stats_.queued[p] = queue_[p].size();
    }
  }
  cv_.notify_all();
  for (auto& s : superseded) complete(s, Outcome::superseded, "superseded by a newer request of the same session", {});
  return r;
}

bool Scheduler::cancel(const RequestKey& key) {
  std::vector<Job> removed;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto k = key.str();
    if (!known_.count(k)) return false;
    for (auto& q : queue_)
      for (auto it = q.begin(); it != q.end(); ++it)
        if (it->key == key) {
          forget_locked(k, it->latest_only_key);
          removed.push_back(std::move(*it));
          q.erase(it);
          break;
        }
    if (removed.empty()) cancel_requests_.insert(k);  // running: the loop drops it
  }
  cv_.notify_all();
  for (auto& j : removed) complete(j, Outcome::cancelled, "cancelled by the client", {});
  return true;
}

void Scheduler::reload(std::function<std::unique_ptr<Engine>()> make, std::function<void(const std::string&)> done) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (reload_make_) {
      done("a reload is already in progress");
      return;
    }
    reload_make_ = std::move(make);
    reload_done_ = std::move(done);
  }
  cv_.notify_all();
}

bool Scheduler::drain(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  draining_ = true;
  cv_.notify_all();
  if (!started_) return known_.empty();
  const auto done = [&] { return known_.empty() || stop_; };
  if (timeout == std::chrono::milliseconds::max()) {
    idle_cv_.wait(lock, done);
    return true;
  }
  return idle_cv_.wait_for(lock, timeout, done);
}

void Scheduler::stop() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (stop_ && !thread_.joinable()) return;
    stop_ = true;
  }
  cv_.notify_all();
  idle_cv_.notify_all();
  if (thread_.joinable()) thread_.join();
  // Whatever is left is answered, never dropped.
  std::vector<Job> left;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto& q : queue_) {
      for (auto& j : q) left.push_back(std::move(j));
      q.clear();
    }
    known_.clear();
  }
  for (auto& a : active_) left.push_back(std::move(a.job));
  active_.clear();
  for (auto& j : left) complete(j, Outcome::rejected, "server stopping", {});
}

void Scheduler::forget_locked(const std::string& k, const std::string& latest_only_key) {
  known_.erase(k);
  if (latest_only_key.empty()) return;
  const auto n = newest_.find(latest_only_key);
  if (n != newest_.end() && n->second == k) newest_.erase(n);
}

SchedulerStats Scheduler::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  SchedulerStats s = stats_;
  s.latest_only_keys = newest_.size();
  for (int p = 0; p < kNumPriorities; ++p) s.queued[p] = queue_[p].size();
  return s;
}

ModelSummary Scheduler::model() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return model_;
}

void Scheduler::complete(Job& job, Outcome outcome, std::string message, JobTimings timings, ModelResult result) {
  metrics_.add("insightmap_requests_total",
               std::string("task=\"") + task_name(job.request.task) + "\",outcome=\"" + outcome_name(outcome) + "\"");
  if (outcome == Outcome::ok) {
    metrics_.observe("insightmap_stage_seconds", "stage=\"queue\"", timings.queue_ms / 1e3);
    metrics_.observe("insightmap_stage_seconds", "stage=\"prefill\"", timings.prefill_ms / 1e3);
    metrics_.observe("insightmap_stage_seconds", "stage=\"decode\"", timings.decode_ms / 1e3);
    if (timings.flow_ms > 0) metrics_.observe("insightmap_stage_seconds", "stage=\"flow\"", timings.flow_ms / 1e3);
  }
  if (!job.on_done) return;
  JobResult r;
  r.outcome = outcome;
  r.message = std::move(message);
  r.result = std::move(result);
  r.timings = timings;
  auto cb = std::move(job.on_done);
  job.on_done = nullptr;
  try {
    cb(std::move(r));
  } catch (const std::exception& e) {
    log_event("error", "reply_failed", {{"request", job.key.str()}, {"error", e.what()}});
  }
}

void Scheduler::loop() {
  for (;;) {
    std::vector<Job> expired, admitted;
    std::set<std::string> cancels;
    std::unordered_map<std::string, std::string> newest;
    bool do_reload = false;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      // Wake at least every 20 ms so queued deadlines expire on time.
      cv_.wait_for(lock, std::chrono::milliseconds(active_.empty() ? 20 : 0), [&] {
        return stop_ || !active_.empty() || !queue_[0].empty() || !queue_[1].empty() || reload_make_;
      });
      if (stop_) return;
      const auto now = Clock::now();
      for (auto& q : queue_)
        for (auto it = q.begin(); it != q.end();) {
          if (it->deadline <= now) {
            forget_locked(it->key.str(), it->latest_only_key);
            expired.push_back(std::move(*it));
            it = q.erase(it);
          } else {
            ++it;
          }
        }
      cancels.swap(cancel_requests_);
      newest = newest_;
      do_reload = static_cast<bool>(reload_make_) && active_.empty();
      // Admission: interactive first, FIFO inside a class; none while a reload waits for slots.
      // Batch work never takes the last slot (when there is more than one): a robot always finds one.
      if (!reload_make_) {
        std::size_t batch_slots = 0;
        for (const auto& a : active_) batch_slots += a.job.priority == Priority::batch ? 1 : 0;
        const std::size_t batch_limit = config_.max_active > 1 ? config_.max_active - 1 : 1;
        while (active_.size() + admitted.size() < config_.max_active) {
          int p = !queue_[0].empty() ? 0 : (!queue_[1].empty() && batch_slots < batch_limit ? 1 : -1);
          if (p < 0) break;
          batch_slots += p == 1 ? 1 : 0;
          admitted.push_back(std::move(queue_[p].front()));
          queue_[p].pop_front();
        }
      }
      for (int p = 0; p < kNumPriorities; ++p) stats_.queued[p] = queue_[p].size();
    }
    for (auto& j : expired) {
      JobTimings t;
      t.queue_ms = ms_since(j.submitted);
      complete(j, Outcome::expired, "deadline passed while queued", t);
    }
    if (do_reload) {
      std::function<std::unique_ptr<Engine>()> make;
      std::function<void(const std::string&)> done;
      {
        std::lock_guard<std::mutex> lock(mutex_);
        make = std::move(reload_make_);
        done = std::move(reload_done_);
        reload_make_ = nullptr;
      }
      std::string error;
      try {
        auto fresh = make();
        if (!fresh) throw std::runtime_error("engine factory returned nothing");
        engine_ = std::move(fresh);
        prefix_cache_.clear();  // the old prefix KV belongs to the old weights
        std::lock_guard<std::mutex> lock(mutex_);
        model_ = engine_->summary();
        ++stats_.engine_generation;
      } catch (const std::exception& e) {
        error = e.what();
      }
      log_event(error.empty() ? "info" : "error", "reload", {{"error", error}, {"checkpoint", model().checkpoint}});
      if (done) done(error);
      continue;
    }
    // Cancellation and supersession of running sequences.
    for (auto it = active_.begin(); it != active_.end();) {
      const auto k = it->job.key.str();
      Outcome o = Outcome::ok;
      if (cancels.count(k)) o = Outcome::cancelled;
      if (!it->job.latest_only_key.empty()) {
        auto n = newest.find(it->job.latest_only_key);
        if (n != newest.end() && n->second != k) o = Outcome::superseded;
      }
      if (o == Outcome::ok) {
        ++it;
        continue;
      }
      Job job = std::move(it->job);
      JobTimings t = it->timings;
      it = active_.erase(it);
      {
        std::lock_guard<std::mutex> lock(mutex_);
        forget_locked(k, job.latest_only_key);
      }
      complete(job, o, o == Outcome::cancelled ? "cancelled by the client" : "superseded by a newer request of the same session", t);
    }
    for (auto& j : admitted) admit(std::move(j));
    {
      std::lock_guard<std::mutex> lock(mutex_);
      stats_.active = active_.size();
    }
    const bool stepping = !active_.empty();
    const double cpu0 = stepping ? process_cpu_seconds() : 0.0;
    if (stepping) step();
    finish_ready();
    if (stepping) metrics_.add("insightmap_stage_cpu_seconds_total", "stage=\"model\"", process_cpu_seconds() - cpu0);
    sweep_active();
    update_gauges();
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (known_.empty()) idle_cv_.notify_all();
    }
  }
}

void Scheduler::use_threads(bool interactive) {
  const int n = interactive ? config_.model_threads : config_.batch_threads;
  if (n == threads_) return;
  engine_->set_threads(n);
  threads_ = n;
}

bool Scheduler::admit(Job job) {
  Active a;
  a.timings.queue_ms = ms_since(job.submitted);
  a.order = next_order_++;
  a.last_step = Clock::now();
  use_threads(job.priority == Priority::interactive);  // a scene prefix is built here
  const auto k = job.key.str();
  try {
    std::shared_ptr<const PrefixState> prefix;
    if (config_.prefix_cache) {
      const std::uint64_t key = engine_->prefix_key(job.request);
      if (key != 0) {
        auto hit = std::find_if(prefix_cache_.begin(), prefix_cache_.end(), [&](const auto& e) { return e.first == key; });
        if (hit != prefix_cache_.end()) {
          prefix_cache_.splice(prefix_cache_.begin(), prefix_cache_, hit);
          prefix = hit->second;
        } else {
          const auto t0 = Clock::now();
          prefix = engine_->build_prefix(job.request);
          const double ms = ms_since(t0);
          a.timings.prefill_ms += ms;
          a.timings.prefill_tokens += prefix->tokens();
          prefix_cache_.emplace_front(key, prefix);
          if (prefix_cache_.size() > config_.prefix_cache_entries) prefix_cache_.pop_back();
          std::lock_guard<std::mutex> lock(mutex_);
          stats_.prefill_tokens += prefix->tokens();
          ++stats_.prefix_builds;
          token_window_.emplace_back(Clock::now(), prefix->tokens());
          metrics_.add("insightmap_prefix_builds_total", "");
          metrics_.add("insightmap_tokens_total", "kind=\"prefill\"", static_cast<double>(prefix->tokens()));
        }
      }
    }
    a.seq = engine_->start(job.request, prefix, config_.max_new_tokens);
    a.timings.cached_tokens = a.seq->cached_tokens();
    if (prefix && a.timings.prefill_tokens == 0) {
      std::lock_guard<std::mutex> lock(mutex_);
      stats_.cached_prefix_tokens += a.timings.cached_tokens;
      metrics_.add("insightmap_tokens_total", "kind=\"cached_prefix\"", static_cast<double>(a.timings.cached_tokens));
    }
  } catch (const std::invalid_argument& e) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      forget_locked(k, job.latest_only_key);
    }
    complete(job, Outcome::invalid, e.what(), a.timings);
    return false;
  } catch (const std::exception& e) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      forget_locked(k, job.latest_only_key);
    }
    log_event("error", "admit_failed", {{"request", k}, {"error", e.what()}});
    complete(job, Outcome::internal, e.what(), a.timings);
    return false;
  }
  a.job = std::move(job);
  active_.push_back(std::move(a));
  return true;
}

void Scheduler::step() {
  std::size_t budget = config_.token_budget;
  std::vector<Active*> decoding, prefilling;
  const auto now = Clock::now();
  const auto batch_wait = std::chrono::milliseconds(config_.batch_max_wait_ms);
  const bool robots = std::any_of(active_.begin(), active_.end(), [](const Active& a) {
    return a.job.priority == Priority::interactive && !(a.seq->prefill_remaining() == 0 && a.seq->finished());
  });
  for (auto& a : active_) {
    // Batch work sits out while a robot's request runs, unless it has waited too long.
    if (robots && a.job.priority == Priority::batch && now - a.last_step < batch_wait) continue;
    a.last_step = now;
    if (a.seq->prefill_remaining() == 0) {
      if (!a.seq->finished()) decoding.push_back(&a);
    } else {
      prefilling.push_back(&a);
    }
  }
  std::stable_sort(prefilling.begin(), prefilling.end(), [](const Active* x, const Active* y) {
    if (x->job.priority != y->job.priority) return x->job.priority < y->job.priority;
    return x->order < y->order;
  });
  use_threads(robots);
  budget -= std::min(budget, decoding.size());
  std::size_t batch = decoding.size();
  std::size_t step_tokens = decoding.size();
  std::size_t prefilled_total = 0;
  for (Active* a : prefilling) {
    if (budget == 0) break;
    const auto t0 = Clock::now();
    std::size_t n = 0;
    try {
      n = engine_->prefill(*a->seq, budget);
    } catch (const std::exception& e) {
      log_event("error", "prefill_failed", {{"request", a->job.key.str()}, {"error", e.what()}});
      a->job.deadline = Clock::time_point::min();  // sweep_active answers it (INTERNAL below)
      a->timings.batch_size = 0;
      continue;
    }
    a->timings.prefill_ms += ms_since(t0);
    a->timings.prefill_tokens += n;
    prefilled_total += n;
    budget -= std::min(budget, n);
    ++batch;
  }
  step_tokens += prefilled_total;
  if (!decoding.empty()) {
    std::vector<Sequence*> seqs;
    seqs.reserve(decoding.size());
    for (auto* a : decoding) seqs.push_back(a->seq.get());
    const auto t0 = Clock::now();
    engine_->decode(seqs);
    const double ms = ms_since(t0);
    for (auto* a : decoding) {
      a->timings.decode_ms += ms;
      ++a->timings.decode_tokens;
    }
  }
  for (auto* list : {&decoding, &prefilling})
    for (Active* a : *list) a->timings.batch_size = std::max(a->timings.batch_size, batch);
  metrics_.observe("insightmap_batch_size", "", static_cast<double>(batch));
  metrics_.add("insightmap_tokens_total", "kind=\"prefill\"", static_cast<double>(prefilled_total));
  metrics_.add("insightmap_tokens_total", "kind=\"decode\"", static_cast<double>(decoding.size()));
  std::lock_guard<std::mutex> lock(mutex_);
  stats_.prefill_tokens += prefilled_total;
  stats_.decode_tokens += decoding.size();
  ++stats_.steps;
  stats_.max_batch = std::max(stats_.max_batch, batch);
  token_window_.emplace_back(Clock::now(), step_tokens);
}

void Scheduler::finish_ready() {
  for (auto it = active_.begin(); it != active_.end();) {
    if (it->seq->prefill_remaining() != 0 || !it->seq->finished()) {
      ++it;
      continue;
    }
    ModelResult result;
    Outcome o = Outcome::ok;
    std::string msg;
    const auto t0 = Clock::now();
    try {
      result = engine_->finish(*it->seq, it->job.request);
    } catch (const std::exception& e) {
      o = Outcome::internal;
      msg = e.what();
    }
    it->timings.flow_ms += it->job.request.want_map ? ms_since(t0) : 0.0;
    Job job = std::move(it->job);
    JobTimings t = it->timings;
    it = active_.erase(it);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      forget_locked(job.key.str(), job.latest_only_key);
    }
    complete(job, o, msg, t, std::move(result));
  }
}

void Scheduler::sweep_active() {
  const auto now = Clock::now();
  for (auto it = active_.begin(); it != active_.end();) {
    if (it->job.deadline > now) {
      ++it;
      continue;
    }
    const bool failed = it->job.deadline == Clock::time_point::min();
    Job job = std::move(it->job);
    JobTimings t = it->timings;
    it = active_.erase(it);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      forget_locked(job.key.str(), job.latest_only_key);
    }
    complete(job, failed ? Outcome::internal : Outcome::expired,
             failed ? "model prefill failed (see server log)" : "deadline passed while running", t);
  }
}

void Scheduler::update_gauges() {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto now = Clock::now();
  while (!token_window_.empty() && now - token_window_.front().first > std::chrono::seconds(10)) token_window_.pop_front();
  std::size_t tokens = 0;
  for (const auto& [t, n] : token_window_) tokens += n;
  const double span = token_window_.empty()
                          ? 0.0
                          : std::max(0.001, std::chrono::duration<double>(now - token_window_.front().first).count());
  stats_.tokens_per_second = span > 0 ? static_cast<double>(tokens) / span : 0.0;
  stats_.active = active_.size();
  metrics_.set("insightmap_tokens_per_second", "", stats_.tokens_per_second);
  metrics_.set("insightmap_active_sequences", "", static_cast<double>(active_.size()));
  for (int p = 0; p < kNumPriorities; ++p)
    metrics_.set("insightmap_queue_depth", std::string("queue=\"") + queue_name(p) + "\"",
                 static_cast<double>(queue_[p].size()));
}

}  // namespace insightmap::server
