// Fault test (issue 18): the real insightmap-train is SIGKILLed 20 times at random moments of a
// run that writes a checkpoint every optimiser step. After every kill, OUTPUT/checkpoints/latest
// names a checkpoint that loads completely (manifest, optimiser moments, state), and a final
// `--resume latest` finishes the run. A kill never leaves a half-written checkpoint behind `latest`.
#include "synthetic.hpp"

#include "insightmap/model/bagel.hpp"
#include "insightmap/train/checkpoint.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <thread>
#include <vector>

extern char** environ;

using namespace insightmap;
namespace fs = std::filesystem;

namespace {

// Starts the trainer with stdout/stderr appended to `log`; returns its pid.
pid_t spawn_trainer(const std::string& config, const std::string& log) {
  const std::string bin = std::string(INSIGHTMAP_BIN_DIR) + "/insightmap-train";
  std::vector<std::string> args{bin, "--no-progress", "--config", config, "--resume", "latest"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, bin.c_str(), &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  return rc == 0 ? pid : -1;
}

}  // namespace

TEST(TrainKill, LatestAlwaysLoadsAfterASigkillDuringCheckpointWrites) {
  const fs::path dir = fs::temp_directory_path() / ("train_kill_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string corpus = (dir / "corpus").string(), out = (dir / "run").string();
  train::fixtures::write_synthetic_corpus(corpus, 40);
  auto j = train::fixtures::micro_train_config(corpus, out);
  j["nav"]["steps"] = 150;
  j["joint"]["steps"] = 150;
  j["checkpoint_every"] = 1;  // a checkpoint write is in progress most of the time
  j["keep_checkpoints"] = 2;
  const std::string config = (dir / "kill.json").string();
  std::ofstream(config) << j.dump(1);
  const std::string log = (dir / "train.log").string();

  std::mt19937 rng(18);
  std::uniform_int_distribution<int> delay_ms(150, 900);
  int killed_running = 0;
  long last_step = -1;
  for (int round = 0; round < 20; ++round) {
    const pid_t pid = spawn_trainer(config, log);
    ASSERT_GT(pid, 0) << "cannot start insightmap-train";
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms(rng)));
    int status = 0;
    if (::waitpid(pid, &status, WNOHANG) == 0) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      ++killed_running;
    } else {
      ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "the trainer failed on its own; see " << log;
    }
    const std::string latest = train::latest_checkpoint(out);
    if (latest.empty()) continue;  // killed before its first checkpoint
    try {
      const auto ck = train::load_checkpoint(latest);
      EXPECT_GE(ck.state.global_step, last_step) << "latest went backwards after round " << round;
      last_step = ck.state.global_step;
      (void)model::Bagel::load(latest);
    } catch (const std::exception& e) {
      FAIL() << "round " << round << ": latest (" << latest << ") does not load: " << e.what();
    }
  }
  std::cout << killed_running << " of 20 kills hit a running trainer; last checkpoint at step " << last_step << "\n";
  // The test only means something if most kills landed mid-run.
  EXPECT_GE(killed_running, 15);

  const pid_t pid = spawn_trainer(config, log);
  ASSERT_GT(pid, 0);
  int status = 0;
  ::waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "the resumed run did not finish; see " << log;
  EXPECT_NO_THROW((void)model::Bagel::load(out + "/final"));
  // 20 interrupted runs leave nothing behind: no half-written copies, keep_checkpoints step dirs.
  int step_dirs = 0;
  for (const auto& e : fs::directory_iterator(fs::path(out) / "checkpoints")) {
    const std::string n = e.path().filename().string();
    EXPECT_EQ(n.find(".tmp"), std::string::npos) << "left behind: " << n;
    EXPECT_EQ(n.find(".old-"), std::string::npos) << "left behind: " << n;
    if (e.is_directory() && n.rfind("step-", 0) == 0) ++step_dirs;
  }
  EXPECT_LE(step_dirs, 2);
  fs::remove_all(dir);
}
