#include "soak.hpp"

#include "insightmap/clients/local_http.hpp"

#include <atomic>
#include <chrono>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace insightmap::bench {

namespace ic = insightmap::clients;
using Clock = std::chrono::steady_clock;

double slope_mb_per_min(const std::vector<std::pair<double, double>>& points, double from_s) {
  double n = 0, st = 0, sm = 0, stt = 0, stm = 0;
  for (const auto& [t, mb] : points) {
    if (t < from_s) continue;
    n += 1, st += t, sm += mb, stt += t * t, stm += t * mb;
  }
  const double den = n * stt - st * st;
  if (n < 2 || den <= 0) return 0.0;
  return 60.0 * (n * stm - st * sm) / den;
}

namespace {

struct Tally {
  std::mutex mu;
  long episodes = 0, steps = 0, qa = 0, ids = 0, errors = 0, internal = 0;
  std::string first_error;
  void error(const std::exception& e) {
    std::lock_guard<std::mutex> lock(mu);
    ++errors;
    if (const auto* s = dynamic_cast<const ic::ServerError*>(&e); s && s->code == wire::INTERNAL) ++internal;
    if (first_error.empty()) first_error = e.what();
  }
};

ic::ClientOptions named(const SoakConfig& c, const std::string& name) {
  ic::ClientOptions o = c.client;
  o.name = name;
  o.client_id.clear();  // a fresh random id
  return o;
}

std::map<std::string, double> scrape(int port) { return ic::parse_prometheus(ic::http_get_local(port, "/metrics")); }

}  // namespace

nlohmann::json run_soak(const SoakConfig& c) {
  if (c.metrics_port <= 0) throw std::invalid_argument("soak: needs the server's metrics port (--metrics-port)");
  if (c.frames.empty()) throw std::invalid_argument("soak: no frames");
  Tally tally;
  std::atomic<bool> stop{false};
  const auto t0 = Clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - t0).count(); };
  std::vector<std::thread> th;
  for (int r = 0; r < c.robots; ++r)
    th.emplace_back([&, r] {
      try {
        ic::Client client(named(c, "soak-robot" + std::to_string(r)));
        client.connect();
        while (!stop.load()) {
          std::string sid;
          try {
            sid = client.open_session("walk to the kitchen and stop at the fridge", c.intrinsics).session_id();
            for (int s = 0; s < c.episode_steps && !stop.load(); ++s) {
              wire::RgbdFrame f = c.frames[static_cast<std::size_t>(s + r) % c.frames.size()];
              f.step(static_cast<std::uint32_t>(s));
              client.observe_act(sid, f);
              std::lock_guard<std::mutex> lock(tally.mu);
              ++tally.steps;
            }
            client.close_session(sid);
            std::lock_guard<std::mutex> lock(tally.mu);
            ++tally.episodes;
          } catch (const std::exception& e) {
            tally.error(e);
            if (!sid.empty()) try {
                client.close_session(sid);
              } catch (const std::exception&) {
              }
          }
        }
      } catch (const std::exception& e) {
        tally.error(e);
      }
    });
  static const char* questions[] = {"what colour is the sofa?", "how many chairs are in the kitchen?",
                                    "where is the bin?", "what is next to the bed?"};
  for (int q = 0; q < c.qa_clients; ++q)
    th.emplace_back([&, q] {
      try {
        ic::Client client(named(c, "soak-qa" + std::to_string(q)));
        client.connect();
        for (std::size_t i = 0; !stop.load(); ++i) {
          try {
            client.qa(c.scene_id, questions[(i + static_cast<std::size_t>(q)) % 4], "");
            std::lock_guard<std::mutex> lock(tally.mu);
            ++tally.qa;
          } catch (const std::exception& e) {
            tally.error(e);
          }
        }
      } catch (const std::exception& e) {
        tally.error(e);
      }
    });
  for (int k = 0; k < c.churn_threads; ++k)
    th.emplace_back([&, k] {
      // Short-lived clients, back to back: each a new participant and client id, one status call, gone.
      for (int i = 0; !stop.load(); ++i) {
        try {
          ic::Client client(named(c, "soak-id" + std::to_string(k) + "-" + std::to_string(i)));
          client.connect();
          client.status();
          std::lock_guard<std::mutex> lock(tally.mu);
          ++tally.ids;
        } catch (const std::exception& e) {
          tally.error(e);
        }
      }
    });
  std::vector<std::pair<double, double>> rss;
  while (elapsed() < c.seconds) {
    const auto m = scrape(c.metrics_port);
    if (const auto it = m.find("process_resident_memory_bytes"); it != m.end())
      rss.emplace_back(elapsed(), it->second / (1024.0 * 1024.0));
    std::this_thread::sleep_for(std::chrono::seconds(1));
  }
  stop = true;
  for (auto& t : th) t.join();
  // The robots closed their sessions; give the server a moment to publish its gauges.
  double sessions = -1;
  for (int i = 0; i < 20; ++i) {
    const auto m = scrape(c.metrics_port);
    if (const auto it = m.find("insightmap_sessions"); it != m.end()) sessions = it->second;
    if (sessions == 0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
  nlohmann::json points = nlohmann::json::array();
  for (const auto& [t, mb] : rss) points.push_back({t, mb});
  const double slope = slope_mb_per_min(rss, c.seconds / 3.0);
  nlohmann::json j = {{"seconds", c.seconds},
                      {"robots", c.robots},
                      {"qa_clients", c.qa_clients},
                      {"episodes", tally.episodes},
                      {"steps", tally.steps},
                      {"qa_answers", tally.qa},
                      {"client_ids", tally.ids + c.robots + c.qa_clients},
                      {"errors", tally.errors},
                      {"internal_replies", tally.internal},
                      {"sessions_after", sessions},
                      {"rss_mb", points},
                      {"rss_start_mb", rss.empty() ? 0.0 : rss.front().second},
                      {"rss_end_mb", rss.empty() ? 0.0 : rss.back().second},
                      {"rss_slope_mb_per_min_last_two_thirds", slope},
                      {"pass", !rss.empty() && slope < 0.5 && tally.internal == 0 && sessions == 0}};
  if (!tally.first_error.empty()) j["first_error"] = tally.first_error;
  return j;
}

}  // namespace insightmap::bench
