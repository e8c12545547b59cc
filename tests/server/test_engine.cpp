#include "test_engine.hpp"

#include <Eigen/Geometry>

#include <chrono>
#include <cstdlib>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace insightmap::server::test_support {

namespace {

void spin_us(double us) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::nanoseconds(static_cast<long long>(us * 1000.0));
  while (std::chrono::steady_clock::now() < end) {
  }
}

std::uint64_t fnv(const std::string& s) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ull;
  return h ? h : 1;
}

class TestPrefix : public PrefixState {
 public:
  explicit TestPrefix(std::size_t n) : n_(n) {}
  std::size_t tokens() const override { return n_; }

 private:
  std::size_t n_;
};

class TestSequence : public Sequence {
 public:
  std::vector<std::size_t> segments;  // token counts still to prefill, in order
  std::size_t total = 0, cached = 0, decoded = 0;
  std::vector<std::string> words;     // the text to "generate", one word per decode step
  int max_new = 0;
  Task task = Task::nav;
  std::size_t context_tokens() const override { return total; }
  std::size_t cached_tokens() const override { return cached; }
  std::size_t prefill_remaining() const override {
    std::size_t n = 0;
    for (auto s : segments) n += s;
    return n;
  }
  std::size_t decoded_tokens() const override { return decoded; }
  bool finished() const override {
    return decoded >= words.size() || decoded >= static_cast<std::size_t>(max_new);
  }
};

class TestEngine : public Engine {
 public:
  explicit TestEngine(const TestEngineConfig& c) : c_(c) {}
  ModelSummary summary() const override {
    ModelSummary m;
    m.checkpoint = c_.checkpoint;
    m.name = "test-engine";
    m.hidden_size = 8;
    m.num_layers = 1;
    m.vocab_size = 256;
    m.num_parameters = 0;
    m.trained = false;
    return m;
  }
  std::uint64_t prefix_key(const ModelRequest& r) const override {
    return r.scene && r.task != Task::nav && r.task != Task::imagine ? fnv(r.scene->id) : 0;
  }
  std::size_t scene_tokens(const ModelRequest& r) const {
    return (r.scene->views.size() + 1) * static_cast<std::size_t>(c_.tokens_per_view) + 20;
  }
  std::shared_ptr<const PrefixState> build_prefix(const ModelRequest& r) override {
    const auto n = scene_tokens(r);
    spin_us(c_.us_per_token * static_cast<double>(n));
    return std::make_shared<TestPrefix>(n);
  }
  std::unique_ptr<Sequence> start(const ModelRequest& r, std::shared_ptr<const PrefixState> prefix,
                                  int max_new_tokens) override {
    auto s = std::make_unique<TestSequence>();
    s->max_new = max_new_tokens;
    s->task = r.task;
    const std::size_t text = r.text.size() / 4 + r.situation.size() / 4 + 8;
    if (r.task == Task::nav || r.task == Task::imagine) {
      if (!r.nav) throw std::invalid_argument("act.session_id: no memory snapshot");
      s->segments.push_back(r.nav->instruction.size() / 4 + 8);
      for (std::size_t i = 0; i < r.nav->history.size(); ++i) s->segments.push_back(static_cast<std::size_t>(c_.tokens_per_view));
      s->segments.push_back(static_cast<std::size_t>(c_.tokens_per_view) * 2);  // current view + map
      s->segments.push_back(text);
    } else {
      if (!r.scene) throw std::invalid_argument("qa.scene_id: no scene");
      if (prefix) {
        s->cached = prefix->tokens();
      } else {
        for (std::size_t i = 0; i <= r.scene->views.size(); ++i)
          s->segments.push_back(static_cast<std::size_t>(c_.tokens_per_view));
        s->segments.push_back(20);
      }
      s->segments.push_back(text);
    }
    s->total = s->cached + s->prefill_remaining();
    std::string out;
    switch (r.task) {
      case Task::nav: out = r.nav->step % 4 == 3 ? "turn left 30 degrees" : "move forward 50 cm"; break;
      case Task::qa:
      case Task::sqa: out = "re: " + r.text; break;
      case Task::ground: out = "[1, 0.10, -0.20, 2.00, 0.40, 0.50, 0.60]"; break;
      case Task::imagine: out = "imagined"; break;
    }
    std::istringstream is(out);
    for (std::string w; is >> w;) s->words.push_back(w);
    return s;
  }
  std::size_t prefill(Sequence& seq, std::size_t budget) override {
    auto& s = static_cast<TestSequence&>(seq);
    std::size_t n = 0;
    while (!s.segments.empty() && (n == 0 || n + s.segments.front() <= budget)) {
      n += s.segments.front();
      s.segments.erase(s.segments.begin());
    }
    spin_us(c_.us_per_token * static_cast<double>(n));
    record("prefill", {s.task});
    return n;
  }
  void decode(const std::vector<Sequence*>& batch) override {
    std::vector<Task> tasks;
    for (auto* q : batch) tasks.push_back(static_cast<TestSequence*>(q)->task);
    record("decode", tasks);
    // A batched decode step costs about one token's worth however many sequences it carries.
    spin_us(c_.us_per_token * (1.0 + 0.1 * static_cast<double>(batch.size())));
    for (auto* q : batch) ++static_cast<TestSequence*>(q)->decoded;
  }
  ModelResult finish(Sequence& seq, const ModelRequest& r) override {
    auto& s = static_cast<TestSequence&>(seq);
    ModelResult m;
    for (std::size_t i = 0; i < s.decoded && i < s.words.size(); ++i) m.text += (i ? " " : "") + s.words[i];
    if (r.task == Task::nav) {
      m.action = m.text.rfind("move forward", 0) == 0 ? 1 : 2;
      m.amount = m.action == 1 ? 0.5f : 0.5235988f;
    } else if (r.task == Task::ground) {
      m.box_ok = true;
      m.frame_index = 0;
      m.box_cam_center = Eigen::Vector3f(0.10f, -0.20f, 2.00f);
      m.box_cam_size = Eigen::Vector3f(0.40f, 0.50f, 0.60f);
      const auto& T = r.scene->views.at(0).T_world_cam;
      m.box_world.center = T * m.box_cam_center;
      m.box_world.size = m.box_cam_size;
      if (!r.proposals.empty()) {
        float best = 1e30f;
        for (std::size_t i = 0; i < r.proposals.size(); ++i) {
          const float d = (r.proposals[i].center - m.box_world.center).norm();
          if (d < best) {
            best = d;
            m.proposal_index = static_cast<int>(i);
          }
        }
        m.refined = true;
        m.refined_world = r.proposals[static_cast<std::size_t>(m.proposal_index)];
      }
      if (r.want_map) m.map_rgb = r.scene->map_rgb.empty() ? cv::Mat(32, 32, CV_8UC3, cv::Scalar(1, 2, 3)) : r.scene->map_rgb.clone();
    } else if (r.task == Task::imagine) {
      cv::Mat base = r.nav->map_rgb.empty() ? cv::Mat(32, 32, CV_8UC3, cv::Scalar(10, 20, 30)) : r.nav->map_rgb;
      m.map_rgb = cv::Scalar(255, 255, 255) - base;
    }
    return m;
  }
  void set_threads(int n) override { threads_ = n; }

 private:
  void record(const char* kind, std::vector<Task> tasks) {
    if (!c_.log) return;
    std::lock_guard<std::mutex> lock(c_.log->m);
    c_.log->calls.push_back({kind, std::move(tasks), threads_});
  }
  TestEngineConfig c_;
  int threads_ = 0;
};

}  // namespace

TestEngineConfig test_engine_config_from_env() {
  TestEngineConfig c;
  if (const char* v = std::getenv("INSIGHTMAP_TEST_ENGINE_US_PER_TOKEN")) c.us_per_token = std::atof(v);
  if (const char* v = std::getenv("INSIGHTMAP_TEST_ENGINE_LOAD_MS")) c.load_ms = std::atoi(v);
  return c;
}

std::unique_ptr<Engine> make_test_engine(const TestEngineConfig& config) {
  if (config.load_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(config.load_ms));
  return std::make_unique<TestEngine>(config);
}

}  // namespace insightmap::server::test_support
