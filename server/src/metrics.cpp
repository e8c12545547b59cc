#include "insightmap/server/metrics.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <fcntl.h>
#include <unistd.h>

#include <cstring>
#include <ctime>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace insightmap::server {

namespace {
// Seconds: 0.1 ms .. 60 s, roughly x2.5 apart (stage latencies span four decades).
const std::vector<double> kSecondsBuckets = {0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025,
                                             0.05,   0.1,     0.25,   0.5,   1.0,    2.5,   5.0,  10.0, 30.0, 60.0};
const std::vector<double> kBatchBuckets = {1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64};

std::string base_name(const std::string& key) { return key.substr(0, key.find('{')); }
std::string label_part(const std::string& key) {
  const auto b = key.find('{');
  return b == std::string::npos ? "" : key.substr(b + 1, key.size() - b - 2);
}
std::string fmt(double v) {
  std::ostringstream os;
  os.precision(12);
  os << v;
  return os.str();
}
}  // namespace

Metrics::Metrics() {
  bucket_bounds_["insightmap_batch_size"] = kBatchBuckets;
}

std::string Metrics::key(const std::string& name, const std::string& labels) {
  return labels.empty() ? name : name + "{" + labels + "}";
}

void Metrics::add(const std::string& name, const std::string& labels, double value) {
  std::lock_guard<std::mutex> lock(mutex_);
  counters_[key(name, labels)] += value;
}

void Metrics::set(const std::string& name, const std::string& labels, double value) {
  std::lock_guard<std::mutex> lock(mutex_);
  gauges_[key(name, labels)] = value;
}

void Metrics::observe(const std::string& name, const std::string& labels, double value) {
  std::lock_guard<std::mutex> lock(mutex_);
  auto& h = histograms_[key(name, labels)];
  if (h.bounds.empty()) {
    auto it = bucket_bounds_.find(name);
    h.bounds = it != bucket_bounds_.end() ? it->second : kSecondsBuckets;
    h.counts.assign(h.bounds.size() + 1, 0);
  }
  size_t i = 0;
  while (i < h.bounds.size() && value > h.bounds[i]) ++i;
  ++h.counts[i];
  h.sum += value;
  ++h.count;
}

double Metrics::get(const std::string& name, const std::string& labels) const {
  std::lock_guard<std::mutex> lock(mutex_);
  const auto k = key(name, labels);
  if (auto it = counters_.find(k); it != counters_.end()) return it->second;
  if (auto it = gauges_.find(k); it != gauges_.end()) return it->second;
  return 0.0;
}

std::uint64_t Metrics::histogram_count(const std::string& name, const std::string& labels) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = histograms_.find(key(name, labels));
  return it == histograms_.end() ? 0 : it->second.count;
}

double process_cpu_seconds() {
  timespec ts{};
  ::clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + static_cast<double>(ts.tv_nsec) * 1e-9;
}

double resident_memory_bytes() {
  std::ifstream statm("/proc/self/statm");
  long pages = 0, resident = 0;
  if (!(statm >> pages >> resident)) return 0.0;
  return static_cast<double>(resident) * static_cast<double>(::sysconf(_SC_PAGESIZE));
}

std::string Metrics::prometheus_text() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::ostringstream os;
  os << "# TYPE process_cpu_seconds_total counter\nprocess_cpu_seconds_total " << fmt(process_cpu_seconds()) << "\n";
  os << "# TYPE process_resident_memory_bytes gauge\nprocess_resident_memory_bytes " << fmt(resident_memory_bytes())
     << "\n";
  std::string last;
  auto header = [&](const std::string& k, const char* type) {
    const auto n = base_name(k);
    if (n == last) return;
    last = n;
    os << "# TYPE " << n << " " << type << "\n";
  };
  for (const auto& [k, v] : counters_) {
    header(k, "counter");
    os << k << " " << fmt(v) << "\n";
  }
  for (const auto& [k, v] : gauges_) {
    header(k, "gauge");
    os << k << " " << fmt(v) << "\n";
  }
  for (const auto& [k, h] : histograms_) {
    header(k, "histogram");
    const auto n = base_name(k);
    const auto l = label_part(k);
    const std::string sep = l.empty() ? "" : l + ",";
    std::uint64_t cum = 0;
    for (size_t i = 0; i < h.bounds.size(); ++i) {
      cum += h.counts[i];
      os << n << "_bucket{" << sep << "le=\"" << fmt(h.bounds[i]) << "\"} " << cum << "\n";
    }
    os << n << "_bucket{" << sep << "le=\"+Inf\"} " << h.count << "\n";
    os << n << "_sum" << (l.empty() ? "" : "{" + l + "}") << " " << fmt(h.sum) << "\n";
    os << n << "_count" << (l.empty() ? "" : "{" + l + "}") << " " << h.count << "\n";
  }
  return os.str();
}

std::vector<std::pair<std::string, double>> Metrics::flatten() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<std::pair<std::string, double>> out;
  for (const auto& [k, v] : counters_) out.emplace_back(k, v);
  for (const auto& [k, v] : gauges_) out.emplace_back(k, v);
  for (const auto& [k, h] : histograms_) {
    const auto n = base_name(k);
    const auto l = label_part(k);
    const std::string suffix = l.empty() ? "" : "{" + l + "}";
    out.emplace_back(n + "_count" + suffix, static_cast<double>(h.count));
    out.emplace_back(n + "_sum" + suffix, h.sum);
  }
  return out;
}

MetricsHttpServer::MetricsHttpServer(const Metrics& metrics, int port, std::function<std::string()> health)
    : metrics_(metrics), health_(std::move(health)) {
  if (port < 0 || port > 65535) throw std::runtime_error("metrics port " + std::to_string(port) + " is out of range");
  fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd_ < 0) throw std::runtime_error(std::string("metrics socket: ") + std::strerror(errno));
  int one = 1;
  ::setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_port = htons(static_cast<uint16_t>(port));
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);  // never reachable from off the host
  if (::bind(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 || ::listen(fd_, 16) != 0) {
    const std::string why = std::strerror(errno);
    ::close(fd_);
    throw std::runtime_error("cannot listen for metrics on 127.0.0.1:" + std::to_string(port) + ": " + why);
  }
  socklen_t len = sizeof(addr);
  ::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len);
  port_ = ntohs(addr.sin_port);
  if (::pipe2(wake_, O_CLOEXEC) != 0) {
    ::close(fd_);
    throw std::runtime_error("metrics: pipe failed");
  }
  thread_ = std::thread([this] { loop(); });
}

MetricsHttpServer::~MetricsHttpServer() {
  const char c = 'x';
  if (::write(wake_[1], &c, 1) < 0) { /* the thread also stops on close below */ }
  if (thread_.joinable()) thread_.join();
  ::close(fd_);
  ::close(wake_[0]);
  ::close(wake_[1]);
}

void MetricsHttpServer::loop() {
  for (;;) {
    pollfd fds[2] = {{fd_, POLLIN, 0}, {wake_[0], POLLIN, 0}};
    if (::poll(fds, 2, -1) < 0) {
      if (errno == EINTR) continue;
      return;
    }
    if (fds[1].revents) return;
    if (!(fds[0].revents & POLLIN)) continue;
    const int c = ::accept4(fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (c < 0) continue;
    // One request per connection; the request line is all we read, and the reply is sent, each
    // bounded by 2 s, so a client that never reads cannot hold this thread (or the shutdown join).
    timeval tv{2, 0};
    ::setsockopt(c, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    ::setsockopt(c, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof(tv));
    char buf[2048];
    const ssize_t n = ::recv(c, buf, sizeof(buf) - 1, 0);
    std::string req = n > 0 ? std::string(buf, static_cast<size_t>(n)) : "";
    std::string status = "200 OK", type = "text/plain; version=0.0.4", body;
    if (req.rfind("GET /metrics", 0) == 0) {
      body = metrics_.prometheus_text();
    } else if (req.rfind("GET /healthz", 0) == 0) {
      body = health_() + "\n";
      type = "text/plain";
    } else {
      status = "404 Not Found";
      type = "text/plain";
      body = "known paths: /metrics, /healthz\n";
    }
    const std::string resp = "HTTP/1.1 " + status + "\r\nContent-Type: " + type +
                             "\r\nContent-Length: " + std::to_string(body.size()) + "\r\nConnection: close\r\n\r\n" + body;
    size_t off = 0;
    while (off < resp.size()) {
      const ssize_t w = ::send(c, resp.data() + off, resp.size() - off, MSG_NOSIGNAL);
      if (w <= 0) break;
      off += static_cast<size_t>(w);
    }
    ::close(c);
  }
}

}  // namespace insightmap::server
