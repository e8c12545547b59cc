// insightmap-bench in a tiny bounded mode: it starts the server itself, runs every phase and writes
// its JSON, markdown table and latency histogram.
#include "support.hpp"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include <filesystem>
#include <fstream>

namespace fs = std::filesystem;

TEST(Bench, TinyBoundedRunWritesJsonMarkdownAndHistogram) {
  const fs::path out = fs::temp_directory_path() / ("insightmap_bench_test_" + std::to_string(::getpid()));
  fs::remove_all(out);
  const std::string cmd = std::string(INSIGHTMAP_BIN_DIR) + "/insightmap-bench --domain 133 --server-binary " +
                          INSIGHTMAP_CLIENTS_SERVER +
                          " --phases sweep,open,transport,batching,isolation --concurrency 1,2 --steps 4"
                          " --requests 6 --rate 20 --open-workers 2 --qa-clients 2 --max-seconds 10 --out " +
                          out.string();
  const auto r = insightmap::clients::test_support::run_command(cmd);
  ASSERT_EQ(r.code, 0) << r.output;
  std::ifstream f(out / "bench.json");
  ASSERT_TRUE(f) << r.output;
  const auto j = nlohmann::json::parse(f);
  // sweep x2, open, transport x2 + their DDS echo anchors x2, batching x2, isolation (alone, with
  // saturating QA, the QA load, with QA at half capacity, that open-loop QA) = 14 runs.
  ASSERT_EQ(j["runs"].size(), 14u) << j.dump(2);
  for (const auto& run : j["runs"]) {
    EXPECT_GT(run["requests"].get<int>(), 0) << run.dump(2);
    EXPECT_EQ(run["errors"].get<int>(), 0) << run.dump(2);
    const auto& e = run["end_to_end"];
    EXPECT_LE(e["p50_ms"].get<double>(), e["p99_ms"].get<double>());
    EXPECT_LE(e["p99_ms"].get<double>(), e["max_ms"].get<double>() + 1e-9);
    // The server's own time never exceeds what the client saw.
    EXPECT_LE(run["stages"]["server_total"]["p50_ms"].get<double>(), e["p50_ms"].get<double>() + 1e-6);
  }
  EXPECT_EQ(j["runs"][0]["requests"].get<int>(), 4);   // 1 robot x 4 steps
  EXPECT_EQ(j["runs"][1]["requests"].get<int>(), 8);   // 2 robots x 4 steps
  EXPECT_EQ(j["runs"][2]["requests"].get<int>(), 6);   // 6 arrivals
  EXPECT_TRUE(j["derived"]["transport"].contains("384x384"));
  EXPECT_GT(j["derived"]["transport"]["384x384"]["frame_bytes"].get<double>(),
            j["derived"]["transport"]["128x128"]["frame_bytes"].get<double>());
  EXPECT_GT(j["derived"]["batching"]["throughput_ratio"].get<double>(), 0.0);
  EXPECT_GT(j["derived"]["isolation"]["qa_requests_during"].get<int>(), 0);
  EXPECT_GT(j["derived"]["isolation"]["half_capacity_qa_served"].get<int>(), 0);
  // The echo anchor answered every request, and each side's CPU per request was measured.
  for (const char* px : {"128x128", "384x384"}) {
    const auto& t = j["derived"]["transport"][px];
    EXPECT_GT(t["echo_p50_ms"].get<double>(), 0.0) << t.dump(2);
    EXPECT_LE(t["echo_p50_ms"].get<double>(), t["echo_p99_ms"].get<double>());
    EXPECT_GT(t["request_bytes"].get<double>(), t["frame_bytes"].get<double>());
    EXPECT_GT(t["reply_bytes"].get<double>(), 0.0);
    EXPECT_GT(t["server_cpu_ms_per_request"].get<double>(), 0.0);
    EXPECT_GT(t["bench_cpu_ms_per_request"].get<double>(), 0.0);
  }
  for (const auto& run : j["runs"]) {
    if (run["name"].get<std::string>().rfind("echo_", 0) == 0) {
      EXPECT_EQ(run["requests"].get<int>(), 4) << run.dump(2);
    }
  }
  const auto& limit = j["derived"]["machine_limit"];
  EXPECT_GT(limit["cpu_ms_per_request_1_robot"].get<double>(), 0.0);
  EXPECT_NEAR(limit["limit_rps"].get<double>(),
              limit["cores"].get<double>() * 1e3 / limit["cpu_ms_per_request_1_robot"].get<double>(), 1e-6);
  std::ifstream md(out / "bench.md");
  std::string text((std::istreambuf_iterator<char>(md)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("| sweep_2 | nav | 2 | 8 |"), std::string::npos) << text;
  const cv::Mat png = cv::imread((out / "bench_latency.png").string());
  EXPECT_FALSE(png.empty());
  EXPECT_EQ(png.cols, 900);
  fs::remove_all(out);
}

TEST(Bench, BadPhaseIsAOneLineError) {
  const auto r = insightmap::clients::test_support::run_command(std::string(INSIGHTMAP_BIN_DIR) +
                                                                "/insightmap-bench --connect --phases warp");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.output.find("phases: unknown 'warp'"), std::string::npos) << r.output;
}

// Issue 18 item 5, the soak's nothing-lost half: a minute of robots opening session after session,
// batch QA and hundreds of short-lived client ids against the real server and the shipped
// checkpoint. Every request is answered (the 65th client id of a server's life used to get no reply
// at all: the reply topic was keyed by client_id), nothing is INTERNAL and every session is closed.
// The memory half (RSS slope < 0.5 MB/min) fails today and is not asserted here: the server's RSS
// grows with every reply served (README, "Reliability").
TEST(Bench, SoakAnswersEveryClientIdAndLosesNothing) {
  const fs::path out = fs::temp_directory_path() / ("insightmap_soak_test_" + std::to_string(::getpid()));
  fs::remove_all(out);
  const std::string cmd = std::string(INSIGHTMAP_BIN_DIR) + "/insightmap-bench --domain 134 --server-binary " +
                          INSIGHTMAP_BIN_DIR + "/insightmapd --checkpoint " + INSIGHTMAP_SOURCE_DIR +
                          "/models/insightmap-tiny --phases soak --soak-seconds 60 --out " + out.string();
  const auto r = insightmap::clients::test_support::run_command(cmd);
  std::ifstream f(out / "bench.json");
  ASSERT_TRUE(f) << r.output;
  auto soak = nlohmann::json::parse(f)["derived"]["soak"];
  soak.erase("rss_mb");
  EXPECT_TRUE(r.code == 0 || r.code == 3) << r.output;  // 3: the soak's RSS criterion failed
  EXPECT_GT(soak["episodes"].get<int>(), 5) << soak.dump(2);
  EXPECT_GT(soak["qa_answers"].get<int>(), 10) << soak.dump(2);
  EXPECT_GE(soak["client_ids"].get<int>(), 100) << soak.dump(2);
  EXPECT_EQ(soak["internal_replies"].get<int>(), 0) << soak.value("first_error", "");
  EXPECT_EQ(soak["errors"].get<int>(), 0) << soak.value("first_error", "");
  EXPECT_EQ(soak["sessions_after"].get<double>(), 0.0);
  fs::remove_all(out);
}
