#pragma once
// Feedback while training: a progress line on stderr (stage, step, the stage's losses, its
// throughput, ETA): on a terminal one line redrawn with '\r'; otherwise (a log file, a pipe) one
// plain line every `every` steps and at the stage's last step, so the file reads line by line;
// the metrics log OUTPUT/metrics.jsonl (one JSON object per line, appended; on resume the lines
// after the resumed step are dropped so the log reads as one run), and OUTPUT/loss.png, a loss
// curve drawn with OpenCV (total, CE, map MSE against the global step).

#include <nlohmann/json.hpp>

#include <chrono>
#include <ostream>
#include <string>
#include <vector>

namespace insightmap::train {

// One named number of a progress line ("loss", "ce", "map"; the VAE stage: "loss", "recon", "kl").
struct ProgressValue {
  const char* name;
  double value;
};

class ProgressBar {
 public:
  // tty: redraw one line with '\r' (a terminal); false: a plain line every `every` (>= 1) steps.
  ProgressBar(std::ostream& os, bool enabled, bool tty = true, int every = 1)
      : os_(os), enabled_(enabled), tty_(tty), every_(every < 1 ? 1 : every) {}
  void start(const std::string& stage, int total_steps, int first_step);
  // tty:  "\r[nav] 120/300 [#####.....] loss 2.3140 ce 0.6100 map 0.4800 1830 tok/s ETA 4m05s"
  // file: "[nav] 120/300 loss 2.3140 ce 0.6100 map 0.4800 1830 tok/s elapsed 1m02s ETA 4m05s\n"
  //       (only when step % every == 0 or step == total). `rate` is in `unit` ("tok/s", "img/s").
  void update(int step, const std::vector<ProgressValue>& values, double rate, const char* unit);
  void finish();

 private:
  std::ostream& os_;
  bool enabled_, tty_;
  int every_;
  bool open_line_ = false;  // a '\r' line is on screen (finish() ends it)
  std::string stage_;
  int total_ = 0, first_ = 0;
  std::chrono::steady_clock::time_point t0_;
};

std::string format_duration(double seconds);  // "1h02m", "4m05s", "12s"

class MetricsLog {
 public:
  // Opens OUTPUT/metrics.jsonl; with resume_step >= 0 keeps only records of "step" <= resume_step.
  MetricsLog(const std::string& path, long resume_step);
  void write(const nlohmann::json& record);  // appends one line and flushes
  const std::vector<nlohmann::json>& records() const { return records_; }

 private:
  std::string path_;
  std::vector<nlohmann::json> records_;
};

// Draws the training records (those with "loss") of `records` to a PNG: total, ce and mse against
// "step", with axes, ticks and a legend (width x height pixels). When records carry navigation
// probe accuracies ("probe_train_acc", "probe_heldout_acc") or closed-loop SR ("closed_loop_sr"),
// a second panel below (height * 3/5, at least 200 px) plots them on [0, 1]. Written atomically.
// Throws std::runtime_error naming the path if it cannot be written.
void plot_loss_curve(const std::vector<nlohmann::json>& records, const std::string& png_path, int width = 900,
                     int height = 500);

}  // namespace insightmap::train
