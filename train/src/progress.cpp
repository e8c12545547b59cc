#include "insightmap/train/progress.hpp"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace insightmap::train {

std::string format_duration(double s) {
  if (!(s >= 0) || !std::isfinite(s)) return "?";
  char buf[32];
  const long t = std::lround(s);
  if (t >= 3600) std::snprintf(buf, sizeof buf, "%ldh%02ldm", t / 3600, (t / 60) % 60);
  else if (t >= 60) std::snprintf(buf, sizeof buf, "%ldm%02lds", t / 60, t % 60);
  else std::snprintf(buf, sizeof buf, "%lds", t);
  return buf;
}

void ProgressBar::start(const std::string& stage, int total_steps, int first_step) {
  stage_ = stage;
  total_ = total_steps;
  first_ = first_step;
  t0_ = std::chrono::steady_clock::now();
}

void ProgressBar::update(int step, const std::vector<ProgressValue>& values, double rate, const char* unit) {
  if (!enabled_) return;
  if (!tty_ && step % every_ != 0 && step != total_) return;
  const double el = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
  const int done = step - first_;
  const double eta = done > 0 ? el / done * (total_ - step) : -1;
  std::string nums;
  char buf[256];
  for (const auto& v : values) {
    std::snprintf(buf, sizeof buf, " %s %.4f", v.name, v.value);
    nums += buf;
  }
  if (tty_) {
    const int width = 20;
    const int fill = total_ > 0 ? std::clamp(width * step / total_, 0, width) : 0;
    std::snprintf(buf, sizeof buf, "\r[%s] %d/%d [%s%s]", stage_.c_str(), step, total_,
                  std::string(fill, '#').c_str(), std::string(width - fill, '.').c_str());
    os_ << buf << nums;
    std::snprintf(buf, sizeof buf, " %.0f %s ETA %s   ", rate, unit, format_duration(eta).c_str());
    os_ << buf << std::flush;
    open_line_ = true;
  } else {
    std::snprintf(buf, sizeof buf, "[%s] %d/%d", stage_.c_str(), step, total_);
    os_ << buf << nums;
    std::snprintf(buf, sizeof buf, " %.1f %s elapsed %s ETA %s\n", rate, unit, format_duration(el).c_str(),
                  format_duration(eta).c_str());
    os_ << buf << std::flush;
  }
}

void ProgressBar::finish() {
  if (enabled_ && open_line_) os_ << "\n" << std::flush;
  open_line_ = false;
}

MetricsLog::MetricsLog(const std::string& path, long resume_step) : path_(path) {
  std::ifstream in(path);
  std::string line;
  while (in && std::getline(in, line)) {
    if (line.empty()) continue;
    try {
      auto j = nlohmann::json::parse(line);
      if (resume_step >= 0 && j.value("step", 0L) > resume_step) continue;
      if (resume_step < 0) continue;  // a fresh run starts a fresh log
      records_.push_back(std::move(j));
    } catch (const std::exception&) {
      // a torn last line of an interrupted run: dropped
    }
  }
  in.close();
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp, std::ios::trunc);
    if (!out) throw std::runtime_error("cannot write metrics log '" + tmp + "'");
    for (const auto& r : records_) out << r.dump() << "\n";
  }
  std::filesystem::rename(tmp, path);
}

void MetricsLog::write(const nlohmann::json& record) {
  records_.push_back(record);
  std::ofstream out(path_, std::ios::app);
  if (!out) throw std::runtime_error("cannot append to metrics log '" + path_ + "'");
  out << record.dump() << "\n";
}

namespace {

struct Series {
  const char* key;    // record key
  const char* label;  // legend
  cv::Scalar colour;  // BGR
  std::vector<cv::Point2d> pts;
};

// One panel: axes, 5 ticks each way, the series as polylines (with dots when `dots`), a legend
// and a title. y from 0 to `ymax` (<= 0: the series' maximum).
void draw_panel(cv::Mat& img, cv::Rect area, const std::vector<Series>& series, double xmin, double xmax, double ymax,
                const std::string& title, bool dots) {
  const int left = area.x + 70, right = 20, top = area.y + 30, bottom = 50;
  const int pw = area.width - 70 - right, ph = area.height - 30 - bottom;
  if (ymax <= 0)
    for (const auto& s : series)
      for (const auto& p : s.pts) ymax = std::max(ymax, p.y);
  if (ymax <= 0) ymax = 1;
  if (xmax <= xmin) xmax = xmin + 1;
  auto px = [&](cv::Point2d p) {
    return cv::Point(left + static_cast<int>((p.x - xmin) / (xmax - xmin) * pw),
                     top + ph - static_cast<int>(std::clamp(p.y / ymax, 0.0, 1.0) * ph));
  };
  cv::rectangle(img, {left, top}, {left + pw, top + ph}, {0, 0, 0}, 1);
  for (int i = 0; i <= 5; ++i) {
    const int y = top + ph - i * ph / 5;
    cv::line(img, {left - 4, y}, {left + pw, y}, {225, 225, 225}, 1);
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.2f", ymax * i / 5);
    cv::putText(img, buf, {area.x + 5, y + 4}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0}, 1, cv::LINE_AA);
    const int x = left + i * pw / 5;
    std::snprintf(buf, sizeof buf, "%.0f", xmin + (xmax - xmin) * i / 5);
    cv::putText(img, buf, {x - 10, top + ph + 18}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0}, 1, cv::LINE_AA);
  }
  cv::putText(img, "optimiser step", {left + pw / 2 - 50, area.y + area.height - 10}, cv::FONT_HERSHEY_SIMPLEX, 0.45,
              {0, 0, 0}, 1, cv::LINE_AA);
  int ly = top + 15;
  for (const auto& s : series) {
    for (size_t i = 1; i < s.pts.size(); ++i) cv::line(img, px(s.pts[i - 1]), px(s.pts[i]), s.colour, 1, cv::LINE_AA);
    if (dots)
      for (const auto& p : s.pts) cv::circle(img, px(p), 3, s.colour, cv::FILLED, cv::LINE_AA);
    if (s.pts.empty()) continue;
    cv::line(img, {left + pw - 150, ly - 4}, {left + pw - 125, ly - 4}, s.colour, 2);
    cv::putText(img, s.label, {left + pw - 120, ly}, cv::FONT_HERSHEY_SIMPLEX, 0.45, s.colour, 1, cv::LINE_AA);
    ly += 18;
  }
  cv::putText(img, title, {left, top - 10}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1, cv::LINE_AA);
}

}  // namespace

void plot_loss_curve(const std::vector<nlohmann::json>& records, const std::string& png_path, int width, int height) {
  std::vector<Series> loss = {{"loss", "loss", {40, 40, 40}, {}}, {"ce", "ce", {200, 90, 20}, {}},
                              {"mse", "mse", {30, 30, 220}, {}}};
  std::vector<Series> acc = {{"probe_train_acc", "probe train", {200, 90, 20}, {}},
                             {"probe_heldout_acc", "probe held-out", {30, 30, 220}, {}},
                             {"closed_loop_sr", "closed-loop SR", {40, 150, 40}, {}}};
  double xmin = 1e300, xmax = -1e300;
  bool any_acc = false;
  for (const auto& r : records) {
    if (!r.contains("step")) continue;
    const bool is_loss = r.contains("loss");
    const double x = r.at("step").get<double>();
    for (auto* group : {&loss, &acc})
      for (auto& s : *group) {
        if (!r.contains(s.key) || !r.at(s.key).is_number() || (group == &loss && !is_loss)) continue;
        const double y = r.at(s.key).get<double>();
        if (!std::isfinite(y)) continue;
        s.pts.push_back({x, y});
        any_acc = any_acc || group == &acc;
        xmin = std::min(xmin, x);
        xmax = std::max(xmax, x);
      }
  }
  // A second panel below the loss when there are navigation probes / closed-loop SR.
  const int acc_h = any_acc ? std::max(200, height * 3 / 5) : 0;
  cv::Mat img(height + acc_h, width, CV_8UC3, cv::Scalar(255, 255, 255));
  draw_panel(img, {0, 0, width, height}, loss, xmin, xmax, 0, "training loss (total = 3 CE + 1 map MSE by default)",
             false);
  if (any_acc)
    draw_panel(img, {0, height, width, acc_h}, acc, xmin, xmax, 1.0,
               "navigation: probe accuracy (exact macro-action), closed-loop SR", true);
  const std::string tmp = png_path + ".tmp." + std::to_string(::getpid()) + ".png";
  if (!cv::imwrite(tmp, img)) throw std::runtime_error("cannot write loss curve '" + tmp + "'");
  std::filesystem::rename(tmp, png_path);
}

}  // namespace insightmap::train
