// insightmap-bench: latency and load benchmark of insightmapd over DDS (docs/benchmark.md).
//
// Phases (--phases, comma list; every phase is bounded by a request count and --max-seconds):
//   sweep      closed loop: N concurrent robots (each its own client + session) doing observe_act
//              steps back to back, for each N of --concurrency.
//   open       open loop: Poisson arrivals at --rate per second on --endpoint (nav | qa), sent at
//              their arrival time whether or not earlier ones finished (a pool of --open-workers
//              clients); latency counts from the arrival time.
//   transport  one robot at 128x128 and at 384x384: client round trip minus the server's own
//              receive -> reply-write time of the same request (timings.total_ms), i.e. the DDS
//              transport and (de)serialisation share of a navigation step; beside it, in the same
//              run, the DDS echo anchor (echo.hpp): the same requests through a bare echo process
//              with the same QoS, topics and reply size, so the overhead reads as a multiple of
//              what the middleware costs.
//   batching   1 robot vs 8 robots: throughput ratio and p50 ratio.
//   isolation  1 robot alone vs 1 robot while --qa-clients clients keep the server saturated with
//              batch QA: navigation p99 ratio; then the same robot while batch QA arrives open loop
//              (Poisson) at half the QA throughput that saturation reached.
//   soak       --soak-seconds of robots opening session after session, batch QA and a churn of
//              short-lived client ids, the server's RSS sampled each second (soak.hpp).
//   security   the cost of DDS Security (docs/security.md): a second server (domain + 1) started with
//              --security-dir KEYS/server, one robot with identity KEYS/bench; rounds of one robot
//              on the open server, then one on the secure server, alternating (--security-rounds):
//              step p50 / p99 and transport overhead (round trip - server time) for each. KEYS
//              (--security-keys) from scripts/dds-security-keys KEYS --robots bench --admin ops.
// Per stage (from the server's StageTimings in every reply): transport (= end to end - total),
// queue, decode_input (image decoding), memory (TSDF + map: spatial update), prefill, decode.
// CPU per request (every run the bench drives alone): the server's process CPU and its spatial /
// model stage CPU from its metrics endpoint (process_cpu_seconds_total,
// insightmap_stage_cpu_seconds_total), the rest of the server ("other": endpoints, DDS, threads
// waking), and the bench process' own CPU (getrusage), each divided by the run's requests.
#include "echo.hpp"
#include "soak.hpp"

#include "insightmap/clients/client.hpp"
#include "insightmap/clients/local_http.hpp"
#include "insightmap/clients/process.hpp"
#include "insightmap/clients/scenes.hpp"
#include "insightmap/clients/stats.hpp"
#include "insightmap/spatial/procedural.hpp"

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <latch>
#include <mutex>
#include <random>
#include <sstream>
#include <thread>

namespace {

namespace ic = insightmap::clients;
namespace wire = insightmap::wire;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

struct Options {
  int domain = 135;
  std::string qos = "localhost";
  bool connect_only = false;
  std::string server_binary, checkpoint, server_log;
  std::vector<std::string> server_args;
  std::string phases = "sweep,transport,batching,isolation";
  std::string concurrency = "1,2,4,8";
  int steps = 40;             // observe_act steps per robot per run
  int width = 128, height = 128;
  std::string encoding = "jpeg";
  double rate = 20.0;         // open loop arrivals per second
  std::string endpoint = "nav";
  int requests = 100;         // open loop arrivals
  int open_workers = 16;
  int qa_clients = 4;
  double max_seconds = 60.0;  // per run
  std::string out_dir = "bench-out";
  int timeout_ms = 30000;
  std::string security_keys;  // keystore for the security phase
  int security_rounds = 3;
  std::string security_dir;   // every client's identity folder ("" = the open domain)
  int metrics_port = 0;       // the server's metrics endpoint (0: a free port for a started server)
  bool echo_server = false;   // run as the transport phase's echo process (internal)
  std::size_t reply_bytes = 0;
  double soak_seconds = 180;
  int soak_robots = 2, soak_qa = 1, soak_churn = 3;
};

struct Sample {
  double e2e_ms = 0;
  wire::StageTimings t;
  std::size_t reply_bytes = 0;
};

// CPU seconds at one instant: the server's (metrics endpoint; < 0 when unreadable) and this process'.
struct CpuSnap {
  double server = -1, spatial = 0, model = 0, client = 0;
};

double self_cpu_seconds() {
  rusage u{};
  ::getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
         static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-6;
}

CpuSnap cpu_snap(int metrics_port) {
  CpuSnap c;
  c.client = self_cpu_seconds();
  if (metrics_port <= 0) return c;
  const auto m = ic::parse_prometheus(ic::http_get_local(metrics_port, "/metrics"));
  const auto get = [&](const std::string& k) {
    const auto it = m.find(k);
    return it == m.end() ? 0.0 : it->second;
  };
  if (m.count("process_cpu_seconds_total")) c.server = get("process_cpu_seconds_total");
  c.spatial = get("insightmap_stage_cpu_seconds_total{stage=\"spatial\"}");
  c.model = get("insightmap_stage_cpu_seconds_total{stage=\"model\"}");
  return c;
}

struct RunResult {
  std::string name, endpoint;
  int concurrency = 0;
  double seconds = 0;
  std::vector<Sample> samples;
  int errors = 0;
  std::string first_error;
  bool has_cpu = false;
  CpuSnap cpu;  // seconds over the run (after - before); server < 0: not measured
  double throughput() const { return seconds > 0 ? static_cast<double>(samples.size()) / seconds : 0; }
};

// Pre-encoded frames (rendered once, so robots spend their time sending, not rendering).
struct FrameSet {
  wire::CameraIntrinsics k;
  std::vector<wire::RgbdFrame> frames;
};

FrameSet make_frames(int width, int height, const std::string& encoding) {
  ic::SceneViewsConfig c;
  c.views = 16;
  c.width = width;
  c.height = height;
  if (encoding == "raw") c.rgb_encoding = wire::ENC_RAW_RGB8, c.depth_encoding = wire::ENC_RAW_DEPTH_F32;
  else if (encoding == "png") c.rgb_encoding = wire::ENC_PNG, c.depth_encoding = wire::ENC_PNG;
  else if (encoding == "jpeg") c.rgb_encoding = wire::ENC_JPEG, c.depth_encoding = wire::ENC_PNG;
  else throw std::invalid_argument("encoding: unknown '" + encoding + "' (raw, png, jpeg)");
  const auto scene = insightmap::spatial::generate_apartment(3);
  FrameSet fs;
  for (auto& v : ic::render_scene_views(scene, c)) {
    fs.k = v.intrinsics();
    wire::RgbdFrame f;
    f.rgb(v.rgb());
    f.depth(v.depth());
    f.T_world_cam(v.T_world_cam());
    fs.frames.push_back(std::move(f));
  }
  return fs;
}

ic::ClientOptions client_options(const Options& o, const std::string& name) {
  ic::ClientOptions co;
  co.domain = o.domain;
  co.qos = o.qos;
  co.name = name;
  co.timeout = std::chrono::milliseconds(o.timeout_ms);
  co.retries = 0;  // a benchmark reports losses instead of hiding them
  co.security_dir = o.security_dir;
  return co;
}

std::string error_text(const std::exception& e) { return e.what(); }

// The closed loop's phases: every robot connected with its session open (ready), steps start
// together (go), every robot done stepping (stepped), sessions may close (release). Time and CPU
// are measured between go and stepped, so connecting and closing do not count.
struct Phases {
  explicit Phases(int robots) : ready(robots), stepped(robots) {}
  std::latch ready, go{1}, stepped, release{1};
};

// One robot: own client and session, `steps` observe_act back to back (or until `stop`).
void robot_loop(const Options& o, const FrameSet& fs, int steps, const std::atomic<bool>& stop, int index,
                Phases& ph, RunResult& out, std::mutex& mu) {
  std::vector<Sample> mine;
  int errors = 0;
  std::string first;
  bool readied = false, stepped = false;
  try {
    ic::Client c(client_options(o, "bench-robot" + std::to_string(index)));
    c.connect();
    const std::string sid = c.open_session("walk to the kitchen and stop at the fridge", fs.k).session_id();
    ph.ready.count_down();
    readied = true;
    ph.go.wait();
    for (int s = 0; s < steps && !stop.load(); ++s) {
      wire::RgbdFrame f = fs.frames[static_cast<std::size_t>(s + index) % fs.frames.size()];
      f.step(static_cast<std::uint32_t>(s));
      wire::Reply r;
      ic::CallStats st;
      try {
        c.observe_act(sid, f, &r, &st);
        mine.push_back({st.round_trip_ms, r.timings(), insightmap::bench::serialized_bytes(r)});
      } catch (const std::exception& e) {
        if (errors++ == 0) first = error_text(e);
      }
    }
    ph.stepped.count_down();
    stepped = true;
    ph.release.wait();
    try {
      c.close_session(sid);
    } catch (const std::exception&) {
    }
  } catch (const std::exception& e) {
    if (errors++ == 0) first = error_text(e);
  }
  if (!readied) ph.ready.count_down();
  if (!stepped) ph.stepped.count_down();
  std::lock_guard<std::mutex> lock(mu);
  out.samples.insert(out.samples.end(), mine.begin(), mine.end());
  out.errors += errors;
  if (out.first_error.empty()) out.first_error = first;
}

RunResult closed_loop(const Options& o, const FrameSet& fs, int robots, const std::string& name) {
  RunResult r;
  r.name = name;
  r.endpoint = "nav";
  r.concurrency = robots;
  std::atomic<bool> stop{false};
  std::mutex mu;
  Phases ph(robots);
  std::vector<std::thread> th;
  for (int i = 0; i < robots; ++i) th.emplace_back([&, i] { robot_loop(o, fs, o.steps, stop, i, ph, r, mu); });
  ph.ready.wait();
  const CpuSnap a = cpu_snap(o.metrics_port);
  const auto t0 = Clock::now();
  ph.go.count_down();
  std::thread timer([&] {
    while (!stop.load() && std::chrono::duration<double>(Clock::now() - t0).count() < o.max_seconds)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    stop = true;
  });
  ph.stepped.wait();
  r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  const CpuSnap b = cpu_snap(o.metrics_port);
  ph.release.count_down();
  stop = true;
  for (auto& t : th) t.join();
  timer.join();
  r.has_cpu = true;
  r.cpu.server = a.server < 0 || b.server < 0 ? -1.0 : b.server - a.server;
  r.cpu.spatial = b.spatial - a.spatial;
  r.cpu.model = b.model - a.model;
  r.cpu.client = b.client - a.client;
  return r;
}

std::string upload_bench_scene(const Options& o) {
  ic::Client c(client_options(o, "bench-scene"));
  c.connect();
  ic::SceneViewsConfig v;
  v.views = 12;
  return c.upload_scene(ic::render_scene_views(insightmap::spatial::generate_apartment(5), v)).scene_id();
}

const char* kQuestions[] = {"what colour is the sofa?", "how many chairs are in the kitchen?",
                            "where is the bin?", "what is next to the bed?"};

// Batch QA clients asking back to back until `stop` (saturation load for the isolation phase).
void qa_loop(const Options& o, const std::string& scene, const std::atomic<bool>& stop, int index, RunResult& out,
             std::mutex& mu) {
  std::vector<Sample> mine;
  int errors = 0;
  try {
    ic::Client c(client_options(o, "bench-qa" + std::to_string(index)));
    c.connect();
    for (int i = 0; !stop.load(); ++i) {
      wire::Reply r;
      ic::CallStats st;
      try {
        c.qa(scene, kQuestions[static_cast<std::size_t>(i + index) % 4], "", &r, &st);
        mine.push_back({st.round_trip_ms, r.timings(), 0});
      } catch (const std::exception&) {
        ++errors;
      }
    }
  } catch (const std::exception&) {
    ++errors;
  }
  std::lock_guard<std::mutex> lock(mu);
  out.samples.insert(out.samples.end(), mine.begin(), mine.end());
  out.errors += errors;
}

RunResult open_loop(const Options& o, const FrameSet& fs, const std::string& scene) {
  RunResult r;
  r.name = "open_" + o.endpoint + "_" + std::to_string(o.rate) + "hz";
  r.endpoint = o.endpoint;
  r.concurrency = o.open_workers;
  std::mt19937_64 rng(17);
  std::exponential_distribution<double> gap(o.rate);
  std::vector<Clock::time_point> arrivals;
  const auto t0 = Clock::now() + std::chrono::milliseconds(200);
  double t = 0;
  for (int i = 0; i < o.requests; ++i) arrivals.push_back(t0 + std::chrono::duration_cast<Clock::duration>(
                                                                     std::chrono::duration<double>(t += gap(rng))));
  std::atomic<std::size_t> next{0};
  std::mutex mu;
  std::vector<std::thread> th;
  for (int w = 0; w < o.open_workers; ++w)
    th.emplace_back([&, w] {
      std::vector<Sample> mine;
      int errors = 0;
      try {
        ic::Client c(client_options(o, "bench-open" + std::to_string(w)));
        c.connect();
        std::string sid;
        std::uint32_t step = 0;
        if (o.endpoint == "nav") sid = c.open_session("go to the bedroom", fs.k).session_id();
        for (;;) {
          const std::size_t i = next.fetch_add(1);
          if (i >= arrivals.size()) break;
          if (std::chrono::duration<double>(arrivals[i] - t0).count() > o.max_seconds) break;
          std::this_thread::sleep_until(arrivals[i]);
          wire::Reply rep;
          try {
            if (o.endpoint == "nav") {
              wire::RgbdFrame f = fs.frames[i % fs.frames.size()];
              f.step(step++);
              c.observe_act(sid, f, &rep);
            } else {
              c.qa(scene, kQuestions[i % 4], "", &rep);
            }
            // Open loop: from the arrival, so time spent waiting for a free worker counts.
            mine.push_back(
                {std::chrono::duration<double, std::milli>(Clock::now() - arrivals[i]).count(), rep.timings(), 0});
          } catch (const std::exception&) {
            ++errors;
          }
        }
      } catch (const std::exception&) {
        ++errors;
      }
      std::lock_guard<std::mutex> lock(mu);
      r.samples.insert(r.samples.end(), mine.begin(), mine.end());
      r.errors += errors;
    });
  for (auto& x : th) x.join();
  r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  return r;
}

RunResult isolation_run(const Options& o, const FrameSet& fs, const std::string& scene, RunResult* qa_out) {
  std::atomic<bool> stop{false};
  std::mutex mu;
  RunResult qa;
  qa.name = "isolation_qa_load";
  qa.endpoint = "qa";
  qa.concurrency = o.qa_clients;
  std::vector<std::thread> th;
  const auto tq = Clock::now();
  for (int i = 0; i < o.qa_clients; ++i) th.emplace_back([&, i] { qa_loop(o, scene, stop, i, qa, mu); });
  std::this_thread::sleep_for(std::chrono::milliseconds(1000));  // let the batch queue fill
  RunResult nav = closed_loop(o, fs, 1, "isolation_nav_with_qa");
  nav.has_cpu = false;  // the QA clients share the server and this process
  stop = true;
  for (auto& t : th) t.join();
  qa.seconds = std::chrono::duration<double>(Clock::now() - tq).count();
  *qa_out = std::move(qa);
  return nav;
}

// A run's CPU in ms per request (0 for a run without samples); server < 0: not measured.
struct CpuPerRequest {
  double server = -1, spatial = 0, model = 0, other = 0, client = 0;
  double total() const { return server < 0 ? 0.0 : server + client; }  // what the machine spent
};

CpuPerRequest cpu_per_request(const RunResult& r) {
  CpuPerRequest c;
  if (r.samples.empty()) return c;
  const double k = 1e3 / static_cast<double>(r.samples.size());
  c.client = k * r.cpu.client;
  if (r.cpu.server < 0) return c;
  c.server = k * r.cpu.server;
  c.spatial = k * r.cpu.spatial;
  c.model = k * r.cpu.model;
  c.other = c.server - c.spatial - c.model;
  return c;
}

json stage_json(const RunResult& r) {
  std::vector<double> e2e, transport, queue, dec, mem, prefill, decode, total;
  double batch = 0;
  for (const auto& s : r.samples) {
    e2e.push_back(s.e2e_ms);
    transport.push_back(std::max(0.0, s.e2e_ms - s.t.total_ms()));
    queue.push_back(s.t.queue_ms());
    dec.push_back(s.t.decode_input_ms());
    mem.push_back(s.t.memory_ms());
    prefill.push_back(s.t.prefill_ms());
    decode.push_back(s.t.decode_ms());
    total.push_back(s.t.total_ms());
    batch += static_cast<double>(s.t.batch_size());
  }
  json j = {{"name", r.name},
            {"endpoint", r.endpoint},
            {"concurrency", r.concurrency},
            {"requests", r.samples.size()},
            {"errors", r.errors},
            {"seconds", r.seconds},
            {"throughput_rps", r.throughput()},
            {"mean_batch_size", r.samples.empty() ? 0.0 : batch / static_cast<double>(r.samples.size())},
            {"end_to_end", ic::to_json(ic::summarize(e2e))},
            {"stages",
             {{"transport", ic::to_json(ic::summarize(transport))},
              {"queue", ic::to_json(ic::summarize(queue))},
              {"image_decode", ic::to_json(ic::summarize(dec))},
              {"spatial_update", ic::to_json(ic::summarize(mem))},
              {"prefill", ic::to_json(ic::summarize(prefill))},
              {"decode", ic::to_json(ic::summarize(decode))},
              {"server_total", ic::to_json(ic::summarize(total))}}}};
  if (!r.first_error.empty()) j["first_error"] = r.first_error;
  if (r.has_cpu && !r.samples.empty()) {
    const CpuPerRequest cpu = cpu_per_request(r);
    json c = {{"client_ms_per_request", cpu.client}};
    if (cpu.server >= 0) {
      c["server_ms_per_request"] = cpu.server;
      c["server_spatial_ms_per_request"] = cpu.spatial;
      c["server_model_ms_per_request"] = cpu.model;
      c["server_other_ms_per_request"] = cpu.other;
    }
    j["cpu"] = c;
  }
  return j;
}

std::vector<double> e2e_of(const RunResult& r) {
  std::vector<double> v;
  for (const auto& s : r.samples) v.push_back(s.e2e_ms);
  return v;
}
double p(const RunResult& r, double q) {
  const auto v = e2e_of(r);
  return v.empty() ? 0.0 : ic::percentile(v, q);
}
double ratio(double a, double b) { return b > 0 ? a / b : 0.0; }

std::vector<int> parse_int_list(const std::string& s, const std::string& what) {
  std::vector<int> out;
  std::stringstream ss(s);
  std::string tok;
  while (std::getline(ss, tok, ',')) {
    try {
      std::size_t used = 0;
      const int v = std::stoi(tok, &used);
      if (used != tok.size() || v < 1 || v > 256) throw std::invalid_argument("");
      out.push_back(v);
    } catch (const std::exception&) {
      throw std::invalid_argument(what + ": '" + tok + "' is not a number in 1-256");
    }
  }
  if (out.empty()) throw std::invalid_argument(what + ": empty list");
  return out;
}

std::string self_binary() {
  std::error_code ec;
  const auto p = std::filesystem::read_symlink("/proc/self/exe", ec);
  if (ec) throw std::runtime_error("cannot read /proc/self/exe: " + ec.message());
  return p.string();
}

// The echo anchor for one frame size: the same observe_act requests, one at a time, through a bare
// echo process (echo.hpp) on `domain` that answers with `reply_bytes`.
RunResult echo_run(const Options& o, const FrameSet& fs, int domain, std::size_t reply_bytes, const std::string& name) {
  ic::ChildProcess echo(self_binary(),
                        {"--echo-server", "--domain", std::to_string(domain), "--qos", o.qos, "--reply-bytes",
                         std::to_string(reply_bytes), "--max-seconds", std::to_string(o.max_seconds + 120)},
                        o.out_dir + "/echo.log");
  insightmap::bench::EchoRequester rq(o.qos, domain);
  rq.connect(30000);
  RunResult r;
  r.name = name;
  r.endpoint = "echo";
  r.concurrency = 1;
  const auto t0 = Clock::now();
  for (int s = 0; s < o.steps && std::chrono::duration<double>(Clock::now() - t0).count() < o.max_seconds; ++s) {
    wire::Request req;
    req.kind(wire::REQ_OBSERVE_ACT);
    req.priority(wire::PRIO_INTERACTIVE);
    req.observe().session_id("echo");
    wire::RgbdFrame f = fs.frames[static_cast<std::size_t>(s) % fs.frames.size()];
    f.step(static_cast<std::uint32_t>(s));
    req.observe().frame(std::move(f));
    try {
      r.samples.push_back({rq.round_trip_ms(std::move(req), o.timeout_ms), {}, reply_bytes});
    } catch (const std::exception& e) {
      if (r.errors++ == 0) r.first_error = e.what();
    }
  }
  r.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  if (echo.stop() != 0) std::fprintf(stderr, "insightmap-bench: the echo process did not exit cleanly (%s/echo.log)\n", o.out_dir.c_str());
  return r;
}

std::string fmt(double v, int prec = 2) {
  char b[64];
  std::snprintf(b, sizeof b, "%.*f", prec, v);
  return b;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"insightmap-bench: closed/open-loop load and latency benchmark of insightmapd over DDS"};
  Options o;
  app.add_option("--domain", o.domain, "DDS domain id")->check(CLI::Range(0, 232));
  app.add_option("--qos", o.qos, "QoS set: localhost | robot_wifi");
  app.add_flag("--connect", o.connect_only, "use a running server on --domain instead of starting one");
  app.add_option("--server-binary", o.server_binary, "insightmapd to start (default: next to this binary)");
  app.add_option("--checkpoint", o.checkpoint, "checkpoint for the started server");
  app.add_option("--server-arg", o.server_args, "extra argument for the started server (repeatable)");
  app.add_option("--server-log", o.server_log, "file for the started server's stderr (default: <out>/server.log)");
  app.add_option("--phases", o.phases, "comma list: sweep, open, transport, batching, isolation, soak, security");
  app.add_option("--concurrency", o.concurrency, "robots per sweep run, comma list");
  app.add_option("--steps", o.steps, "observe_act steps per robot per run (bounded mode)")->check(CLI::Range(1, 100000));
  app.add_option("--width", o.width, "frame width for sweep/open/batching/isolation")->check(CLI::Range(16, 1024));
  app.add_option("--height", o.height, "frame height")->check(CLI::Range(16, 1024));
  app.add_option("--encoding", o.encoding, "raw | png | jpeg");
  app.add_option("--rate", o.rate, "open loop: arrivals per second")->check(CLI::PositiveNumber);
  app.add_option("--endpoint", o.endpoint, "open loop endpoint: nav | qa");
  app.add_option("--requests", o.requests, "open loop: arrivals in all")->check(CLI::Range(1, 1000000));
  app.add_option("--open-workers", o.open_workers, "open loop: client pool size")->check(CLI::Range(1, 256));
  app.add_option("--qa-clients", o.qa_clients, "isolation: batch QA clients saturating the server")->check(CLI::Range(1, 256));
  app.add_option("--max-seconds", o.max_seconds, "time limit per run")->check(CLI::PositiveNumber);
  app.add_option("--timeout-ms", o.timeout_ms, "per-request timeout")->check(CLI::PositiveNumber);
  app.add_option("--out", o.out_dir, "output directory: bench.json, bench.md, bench_latency.png");
  app.add_option("--security-keys", o.security_keys,
                 "security phase: keystore of scripts/dds-security-keys with a robot identity 'bench'");
  app.add_option("--security-rounds", o.security_rounds, "security phase: alternating off/on rounds of --steps")
      ->check(CLI::Range(1, 100));
  app.add_option("--soak-seconds", o.soak_seconds, "soak phase: length in seconds")->check(CLI::Range(5.0, 86400.0));
  app.add_option("--soak-robots", o.soak_robots, "soak phase: robots opening session after session")->check(CLI::Range(0, 64));
  app.add_option("--soak-qa", o.soak_qa, "soak phase: batch QA clients")->check(CLI::Range(0, 64));
  app.add_option("--soak-churn", o.soak_churn, "soak phase: threads creating short-lived clients")->check(CLI::Range(0, 64));
  app.add_option("--metrics-port", o.metrics_port,
                 "the server's metrics port for CPU accounting (with --connect; a started server gets a free one)")
      ->check(CLI::Range(0, 65535));
  app.add_flag("--echo-server", o.echo_server, "internal: serve as the transport phase's DDS echo")->group("");
  app.add_option("--reply-bytes", o.reply_bytes, "internal: the echo's reply size")->group("");
  CLI11_PARSE(app, argc, argv);
  if (o.echo_server) {
    try {
      return insightmap::bench::run_echo_server(o.qos, o.domain, o.reply_bytes, o.max_seconds);
    } catch (const std::exception& e) {
      std::cerr << "insightmap-bench --echo-server: " << e.what() << "\n";
      return 1;
    }
  }
  try {
    if (o.endpoint != "nav" && o.endpoint != "qa") throw std::invalid_argument("endpoint: '" + o.endpoint + "' (nav, qa)");
    std::vector<std::string> phases;
    {
      std::stringstream ss(o.phases);
      std::string t;
      while (std::getline(ss, t, ','))
        if (t == "sweep" || t == "open" || t == "transport" || t == "batching" || t == "isolation" || t == "soak" ||
            t == "security")
          phases.push_back(t);
        else
          throw std::invalid_argument("phases: unknown '" + t +
                                      "' (sweep, open, transport, batching, isolation, soak, security)");
    }
    if (std::find(phases.begin(), phases.end(), "security") != phases.end() && o.security_keys.empty())
      throw std::invalid_argument("phases: security needs --security-keys DIR");
    auto want = [&](const char* n) { return std::find(phases.begin(), phases.end(), n) != phases.end(); };
    const auto sweep = parse_int_list(o.concurrency, "concurrency");
    std::filesystem::create_directories(o.out_dir);

    const auto start_server = [&](int domain, const std::vector<std::string>& more, const std::string& log) {
      std::vector<std::string> args{"--domain", std::to_string(domain), "--qos", o.qos, "--metrics-port",
                                    std::to_string(domain == o.domain ? o.metrics_port : -1),
                                    "--log-level", "warn", "--exit-after-idle", "600"};
      if (!o.checkpoint.empty()) args.insert(args.end(), {"--checkpoint", o.checkpoint});
      args.insert(args.end(), o.server_args.begin(), o.server_args.end());
      args.insert(args.end(), more.begin(), more.end());
      return std::make_unique<ic::ChildProcess>(o.server_binary.empty() ? ic::default_server_binary() : o.server_binary,
                                                args, log);
    };
    std::unique_ptr<ic::ChildProcess> server, secure_server;
    if (!o.connect_only && o.metrics_port == 0) o.metrics_port = ic::free_local_port();
    if (!o.connect_only) server = start_server(o.domain, {}, o.server_log.empty() ? o.out_dir + "/server.log" : o.server_log);
    ic::Client control(client_options(o, "bench-control"));
    ic::ServerInfo info;
    {
      const auto deadline = Clock::now() + std::chrono::seconds(120);
      for (;;) {
        if (server && !server->running())
          throw std::runtime_error("the server exited before it was ready (see " +
                                   (o.server_log.empty() ? o.out_dir + "/server.log" : o.server_log) + ")");
        try {
          info = control.connect();
          if (control.status().health() == wire::READY) break;
        } catch (const ic::TimeoutError&) {
        }
        if (Clock::now() > deadline) throw std::runtime_error("no READY server on domain " + std::to_string(o.domain));
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
      }
    }
    std::printf("server %s, model %s; phases %s\n", info.server_version.c_str(), info.model.name().c_str(),
                o.phases.c_str());
    const FrameSet frames = make_frames(o.width, o.height, o.encoding);
    std::string scene;
    if (want("isolation") || want("soak") || (want("open") && o.endpoint == "qa")) scene = upload_bench_scene(o);

    std::vector<RunResult> runs;
    json derived = json::object();
    std::vector<ic::Series> hist;
    auto record = [&](RunResult r) {
      std::printf("  %-28s n=%-5zu err=%-3d p50 %8.2f  p99 %8.2f ms  %7.2f req/s\n", r.name.c_str(), r.samples.size(),
                  r.errors, p(r, 50), p(r, 99), r.throughput());
      runs.push_back(std::move(r));
      return runs.size() - 1;
    };
    if (want("sweep"))
      for (int n : sweep)
        hist.push_back({"nav x" + std::to_string(n),
                        e2e_of(runs[record(closed_loop(o, frames, n, "sweep_" + std::to_string(n)))])});
    if (want("open")) {
      const auto i = record(open_loop(o, frames, scene));
      hist.push_back({runs[i].name, e2e_of(runs[i])});
    }
    if (want("transport")) {
      json t = json::object();
      for (int px : {128, 384}) {
        const FrameSet fs = make_frames(px, px, o.encoding);
        const auto i = record(closed_loop(o, fs, 1, "transport_" + std::to_string(px)));
        std::vector<double> diff, reply_bytes;
        for (const auto& s : runs[i].samples) diff.push_back(s.e2e_ms - s.t.total_ms());
        for (const auto& s : runs[i].samples) reply_bytes.push_back(static_cast<double>(s.reply_bytes));
        const auto d = ic::summarize(diff);
        std::vector<double> tot;
        for (const auto& s : runs[i].samples) tot.push_back(s.t.total_ms());
        // The echo answers with our median reply size, on a domain of its own (security uses +1).
        const auto rb = static_cast<std::size_t>(reply_bytes.empty() ? 0.0 : ic::percentile(reply_bytes, 50));
        const auto e = record(echo_run(o, fs, o.domain + 2, rb, "echo_" + std::to_string(px)));
        wire::Request req;
        req.kind(wire::REQ_OBSERVE_ACT);
        req.observe().frame(fs.frames.front());
        const RunResult& ours = runs[i];
        t[std::to_string(px) + "x" + std::to_string(px)] = {
            {"round_trip_p50_ms", p(ours, 50)},
            {"in_process_p50_ms", tot.empty() ? 0.0 : ic::percentile(tot, 50)},
            {"overhead_p50_ms", d.p50},
            {"overhead_p99_ms", d.p99},
            {"echo_p50_ms", p(runs[e], 50)},
            {"echo_p99_ms", p(runs[e], 99)},
            {"overhead_over_echo_p50", ratio(d.p50, p(runs[e], 50))},
            {"overhead_over_echo_p99", ratio(d.p99, p(runs[e], 99))},
            {"request_bytes", insightmap::bench::serialized_bytes(req)},
            {"reply_bytes", rb},
            {"frame_bytes", fs.frames.front().rgb().data().size() + fs.frames.front().depth().data().size()},
            {"server_cpu_ms_per_request", cpu_per_request(ours).server},
            {"server_cpu_outside_model_spatial_ms_per_request", cpu_per_request(ours).other},
            {"bench_cpu_ms_per_request", cpu_per_request(ours).client},
            {"targets", "overhead p50 <= 1 ms and <= 3x echo; p99 <= 3 ms; server CPU outside model+spatial <= 2 ms"}};
      }
      derived["transport"] = t;
    }
    if (want("security")) {
      // The same server binary, config and frames with DDS Security on (domain + 1), one robot each,
      // in alternating rounds so both see the same machine load.
      Options so = o;
      so.domain = o.domain + 1;
      so.security_dir = o.security_keys + "/bench";
      so.metrics_port = 0;  // the secure server serves no metrics here
      if (!o.connect_only)
        secure_server = start_server(so.domain, {"--security-dir", o.security_keys + "/server"},
                                     o.out_dir + "/server-secure.log");
      {
        ic::Client probe(client_options(so, "bench-secure-control"));
        const auto deadline = Clock::now() + std::chrono::seconds(120);
        for (;;) {
          if (secure_server && !secure_server->running())
            throw std::runtime_error("the secure server exited (see " + o.out_dir + "/server-secure.log)");
          try {
            probe.connect();
            if (probe.status().health() == wire::READY) break;
          } catch (const ic::TimeoutError&) {
          }
          if (Clock::now() > deadline) throw std::runtime_error("no READY secure server on domain " + std::to_string(so.domain));
          std::this_thread::sleep_for(std::chrono::milliseconds(200));
        }
      }
      RunResult off, on;
      off.name = "security_off", on.name = "security_on";
      off.endpoint = on.endpoint = "nav";
      off.concurrency = on.concurrency = 1;
      for (int round = 0; round < o.security_rounds; ++round) {
        for (auto* side : {&off, &on}) {
          RunResult r = closed_loop(side == &on ? so : o, frames, 1, side->name);
          side->samples.insert(side->samples.end(), r.samples.begin(), r.samples.end());
          side->seconds += r.seconds;
          side->errors += r.errors;
          if (side->first_error.empty()) side->first_error = r.first_error;
        }
      }
      const auto a = record(std::move(off));
      const auto b = record(std::move(on));
      json sec = json::object();
      for (const auto i : {a, b}) {
        std::vector<double> diff;
        for (const auto& smp : runs[i].samples) diff.push_back(smp.e2e_ms - smp.t.total_ms());
        const auto d = ic::summarize(diff);
        sec[runs[i].name] = {{"step_p50_ms", p(runs[i], 50)}, {"step_p99_ms", p(runs[i], 99)},
                             {"transport_p50_ms", d.p50}, {"transport_p99_ms", d.p99},
                             {"n", runs[i].samples.size()}, {"errors", runs[i].errors}};
      }
      sec["step_p50_ratio"] = ratio(p(runs[b], 50), p(runs[a], 50));
      sec["step_p99_ratio"] = ratio(p(runs[b], 99), p(runs[a], 99));
      sec["rounds"] = o.security_rounds;
      derived["security"] = sec;
      hist.push_back({"nav, security off", e2e_of(runs[a])});
      hist.push_back({"nav, security on", e2e_of(runs[b])});
    }
    if (want("batching")) {
      const auto a = record(closed_loop(o, frames, 1, "batching_1"));
      const auto b = record(closed_loop(o, frames, 8, "batching_8"));
      // What the cores allow: each request costs (server + bench) CPU; with C cores the machine
      // completes at most C / that per second, and 8 closed-loop robots sharing it wait 8 / limit.
      const double cores = static_cast<double>(std::thread::hardware_concurrency());
      const double cpu_ms = cpu_per_request(runs[a]).total();
      const double limit_rps = cpu_ms > 0 ? cores * 1e3 / cpu_ms : 0.0;
      derived["machine_limit"] = {
          {"cores", cores},
          {"cpu_ms_per_request_1_robot", cpu_ms},
          {"cpu_ms_per_request_8_robots", cpu_per_request(runs[b]).total()},
          {"limit_rps", limit_rps},
          {"throughput_8_fraction_of_limit", ratio(runs[b].throughput(), limit_rps)},
          {"p50_8_implied_by_limit_ms", limit_rps > 0 ? 8e3 / limit_rps : 0.0},
          {"p50_8_over_implied", limit_rps > 0 ? ratio(p(runs[b], 50), 8e3 / limit_rps) : 0.0},
          {"target", "throughput >= 0.8 of limit at p50 <= 2x the implied p50"}};
      derived["batching"] = {{"throughput_1_rps", runs[a].throughput()},
                             {"throughput_8_rps", runs[b].throughput()},
                             {"throughput_ratio", ratio(runs[b].throughput(), runs[a].throughput())},
                             {"p50_1_ms", p(runs[a], 50)},
                             {"p50_8_ms", p(runs[b], 50)},
                             {"p50_ratio", ratio(p(runs[b], 50), p(runs[a], 50))},
                             {"target", "throughput ratio >= 3 at p50 ratio <= 2"}};
    }
    if (want("isolation")) {
      const auto a = record(closed_loop(o, frames, 1, "isolation_nav_alone"));
      RunResult qa;
      const auto b = record(isolation_run(o, frames, scene, &qa));
      const auto q = record(std::move(qa));
      // Then batch QA offered open loop (Poisson) at half the QA capacity just measured, for about
      // as long as the robot's run takes alone.
      Options half = o;
      half.endpoint = "qa";
      half.rate = 0.5 * runs[q].throughput();
      half.requests = std::max(10, static_cast<int>(half.rate * (runs[a].seconds + 1.0)));
      RunResult open_qa;
      std::thread offered([&] { open_qa = open_loop(half, frames, scene); });
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
      RunResult with_open = closed_loop(o, frames, 1, "isolation_nav_with_half_qa");
      with_open.has_cpu = false;  // shared with the QA load
      offered.join();
      open_qa.name = "isolation_qa_open_half";
      const auto c = record(std::move(with_open));
      const auto h = record(std::move(open_qa));
      derived["isolation"] = {{"nav_p99_alone_ms", p(runs[a], 99)},
                              {"nav_p99_with_qa_ms", p(runs[b], 99)},
                              {"p99_ratio", ratio(p(runs[b], 99), p(runs[a], 99))},
                              {"qa_requests_during", runs[q].samples.size()},
                              {"qa_throughput_rps", runs[q].throughput()},
                              {"target", "p99 ratio <= 1.5 under saturating QA"},
                              {"half_capacity_qa_offered_rps", half.rate},
                              {"half_capacity_qa_served", runs[h].samples.size()},
                              {"nav_p99_with_half_qa_ms", p(runs[c], 99)},
                              {"p99_ratio_half_qa", ratio(p(runs[c], 99), p(runs[a], 99))},
                              {"target_half_qa", "p99 ratio <= 1.5 with QA open loop at 50 % of capacity"}};
      hist.push_back({"nav alone", e2e_of(runs[a])});
      hist.push_back({"nav with QA load", e2e_of(runs[b])});
      hist.push_back({"nav with QA at half capacity", e2e_of(runs[c])});
    }
    if (want("soak")) {
      insightmap::bench::SoakConfig sc;
      sc.seconds = o.soak_seconds;
      sc.robots = o.soak_robots;
      sc.qa_clients = o.soak_qa;
      sc.churn_threads = o.soak_churn;
      sc.metrics_port = o.metrics_port;
      sc.client = client_options(o, "soak");
      sc.intrinsics = frames.k;
      sc.frames = frames.frames;
      sc.scene_id = scene;
      const json soak = insightmap::bench::run_soak(sc);
      std::printf("  soak: %.0f s, %ld episodes, %ld QA answers, %ld client ids, %ld errors (%ld INTERNAL); RSS %.1f -> "
                  "%.1f MB, slope %.3f MB/min; sessions after %.0f; %s\n",
                  o.soak_seconds, soak["episodes"].get<long>(), soak["qa_answers"].get<long>(),
                  soak["client_ids"].get<long>(), soak["errors"].get<long>(), soak["internal_replies"].get<long>(),
                  soak["rss_start_mb"].get<double>(), soak["rss_end_mb"].get<double>(),
                  soak["rss_slope_mb_per_min_last_two_thirds"].get<double>(), soak["sessions_after"].get<double>(),
                  soak["pass"].get<bool>() ? "PASS" : "FAIL");
      derived["soak"] = soak;
    }
    json out = {{"server", {{"version", info.server_version}, {"model", info.model.name()},
                            {"checkpoint", info.model.checkpoint()}, {"trained", info.model.trained()}}},
                {"options",
                 {{"phases", o.phases}, {"concurrency", o.concurrency}, {"steps", o.steps}, {"width", o.width},
                  {"height", o.height}, {"encoding", o.encoding}, {"rate", o.rate}, {"endpoint", o.endpoint},
                  {"requests", o.requests}, {"qa_clients", o.qa_clients}, {"qos", o.qos}}},
                {"hardware_threads", std::thread::hardware_concurrency()},
                {"runs", json::array()},
                {"derived", derived}};
    std::ostringstream md;
    md << "| run | endpoint | conc. | n | err | req/s | p50 | p90 | p99 | p99.9 | transport p50 | queue p50 | "
          "image decode p50 | spatial p50 | prefill p50 | decode p50 |\n"
       << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const auto& r : runs) {
      const json j = stage_json(r);
      out["runs"].push_back(j);
      const auto& e = j["end_to_end"];
      const auto& s = j["stages"];
      md << "| " << r.name << " | " << r.endpoint << " | " << r.concurrency << " | " << r.samples.size() << " | "
         << r.errors << " | " << fmt(r.throughput()) << " | " << fmt(e["p50_ms"].get<double>()) << " | " << fmt(e["p90_ms"].get<double>()) << " | "
         << fmt(e["p99_ms"].get<double>()) << " | " << fmt(e["p99.9_ms"].get<double>()) << " | " << fmt(s["transport"]["p50_ms"].get<double>()) << " | "
         << fmt(s["queue"]["p50_ms"].get<double>()) << " | " << fmt(s["image_decode"]["p50_ms"].get<double>()) << " | "
         << fmt(s["spatial_update"]["p50_ms"].get<double>()) << " | " << fmt(s["prefill"]["p50_ms"].get<double>()) << " | "
         << fmt(s["decode"]["p50_ms"].get<double>()) << " |\n";
    }
    md << "\nLatencies in ms (end to end = client write -> reply; open loop: arrival -> reply; echo: the bare DDS "
          "echo anchor).\n\n"
       << "| run | n | server CPU ms/req | spatial | model | other | bench CPU ms/req |\n|---|---|---|---|---|---|---|\n";
    for (const auto& r : runs) {
      const CpuPerRequest c = cpu_per_request(r);
      if (!r.has_cpu || r.samples.empty() || c.server < 0) continue;
      md << "| " << r.name << " | " << r.samples.size() << " | " << fmt(c.server) << " | " << fmt(c.spatial) << " | "
         << fmt(c.model) << " | " << fmt(c.other) << " | " << fmt(c.client) << " |\n";
    }
    if (!derived.empty()) md << "\nDerived:\n\n```json\n" << derived.dump(2) << "\n```\n";
    ic::write_file_atomic(o.out_dir + "/bench.json", out.dump(2) + "\n");
    ic::write_file_atomic(o.out_dir + "/bench.md", md.str());
    if (hist.empty())
      for (const auto& r : runs) hist.push_back({r.name, e2e_of(r)});
    ic::write_histogram_png(hist, "insightmapd end-to-end latency (" + info.model.name() + ")",
                            o.out_dir + "/bench_latency.png");
    std::printf("%s\nwrote %s/bench.json, bench.md, bench_latency.png\n", derived.dump(2).c_str(), o.out_dir.c_str());
    int rc = 0;
    for (auto* srv : {&server, &secure_server}) {
      if (!*srv) continue;
      const int code = (*srv)->stop();
      if (code != 0) {
        std::fprintf(stderr, "insightmap-bench: the server exited with %d\n", code);
        rc = 2;
      }
    }
    if (derived.contains("soak") && !derived["soak"]["pass"].get<bool>()) {
      std::fprintf(stderr, "insightmap-bench: soak failed (bench.json derived.soak)\n");
      rc = 3;
    }
    return rc;
  } catch (const std::exception& e) {
    std::cerr << "insightmap-bench: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
