// Process metrics in Prometheus' text exposition format (version 0.0.4), and the tiny HTTP
// responder that serves them on 127.0.0.1 only. The same figures go into the status reply.
//
// Series are created on first use; names follow Prometheus conventions:
//   insightmap_requests_total{task,outcome}      counter
//   insightmap_stage_seconds{stage}              histogram (queue, decode_input, memory, prefill,
//                                                 decode, flow, total)
//   insightmap_batch_size                        histogram (sequences per scheduler step)
//   insightmap_queue_depth{queue}                gauge
//   insightmap_sessions / insightmap_scenes      gauge
//   insightmap_tokens_total{kind}                counter (prefill, cached_prefix, decode)
//   insightmap_tokens_per_second                 gauge
//   insightmap_stage_cpu_seconds_total{stage}    counter: process CPU (every thread, OpenMP workers
//                                                 included) while a stage ran: spatial (TSDF + map
//                                                 of an observe), model (a scheduler step: prefill,
//                                                 decode, finish). Exact per request when one request
//                                                 is in flight; with several, a stage's figure also
//                                                 holds what other threads did meanwhile.
//   process_cpu_seconds_total                    counter: user + system CPU of the whole process,
//                                                 read when the text is rendered
//   process_resident_memory_bytes                gauge: resident set size (/proc/self/statm), read
//                                                 when the text is rendered
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace insightmap::server {

// User + system CPU of this process, all threads, in seconds (CLOCK_PROCESS_CPUTIME_ID).
double process_cpu_seconds();
// Resident set size of this process in bytes (/proc/self/statm); 0 when unreadable.
double resident_memory_bytes();

class Metrics {
 public:
  Metrics();
  // labels: "task=\"qa\",outcome=\"ok\"" style, without braces; "" for none.
  void add(const std::string& name, const std::string& labels, double value = 1.0);
  void set(const std::string& name, const std::string& labels, double value);
  void observe(const std::string& name, const std::string& labels, double value);
  double get(const std::string& name, const std::string& labels) const;  // counter or gauge; 0 if absent
  std::uint64_t histogram_count(const std::string& name, const std::string& labels) const;

  std::string prometheus_text() const;
  // Every counter and gauge plus each histogram's _count and _sum, as ("name{labels}", value).
  std::vector<std::pair<std::string, double>> flatten() const;

 private:
  struct Histogram {
    std::vector<double> bounds;
    std::vector<std::uint64_t> counts;  // per bucket (not cumulative), last = +Inf
    double sum = 0.0;
    std::uint64_t count = 0;
  };
  static std::string key(const std::string& name, const std::string& labels);
  mutable std::mutex mutex_;
  std::map<std::string, double> counters_, gauges_;  // key -> value
  std::map<std::string, Histogram> histograms_;
  std::map<std::string, std::vector<double>> bucket_bounds_;  // per histogram name
};

// Serves GET /metrics (and GET /healthz) on 127.0.0.1:port from its own thread. port 0 picks a free
// port (see port()). Throws std::runtime_error naming the port when it cannot bind.
class MetricsHttpServer {
 public:
  MetricsHttpServer(const Metrics& metrics, int port, std::function<std::string()> health);
  ~MetricsHttpServer();
  MetricsHttpServer(const MetricsHttpServer&) = delete;
  MetricsHttpServer& operator=(const MetricsHttpServer&) = delete;
  int port() const { return port_; }

 private:
  void loop();
  const Metrics& metrics_;
  std::function<std::string()> health_;
  int fd_ = -1;
  int port_ = 0;
  int wake_[2] = {-1, -1};
  std::thread thread_;
};

}  // namespace insightmap::server
