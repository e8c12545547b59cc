#include "insightmap/foundation/parallel.hpp"

#include <algorithm>
#include <atomic>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace insightmap::foundation {

namespace {

// Shared by the workers of one call: the next item, the first exception.
struct Batch {
  Batch(std::size_t items, const std::function<void(std::size_t, int)>& f) : n(items), fn(f) {}
  std::size_t n;
  const std::function<void(std::size_t, int)>& fn;
  std::atomic<std::size_t> next{0};
  std::atomic<bool> failed{false};
  std::mutex mu;
  std::exception_ptr error;

  void work(int worker) noexcept {
    for (;;) {
      if (failed.load(std::memory_order_acquire)) return;
      const std::size_t i = next.fetch_add(1, std::memory_order_relaxed);
      if (i >= n) return;
      try {
        fn(i, worker);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mu);
        if (!error) error = std::current_exception();
        failed.store(true, std::memory_order_release);
        return;
      }
    }
  }
};

int worker_count(int threads, std::size_t n) {
  return static_cast<int>(std::max<std::size_t>(1, std::min<std::size_t>(static_cast<std::size_t>(std::max(1, threads)), n)));
}

// Starts `count` threads running batch.work(first + k). If a thread cannot be started, the ones that
// were are joined and the std::system_error is rethrown.
std::vector<std::thread> start(Batch& batch, int first, int count) {
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(count));
  try {
    for (int k = 0; k < count; ++k) pool.emplace_back([&batch, w = first + k] { batch.work(w); });
  } catch (...) {
    batch.failed.store(true);
    for (auto& t : pool) t.join();
    throw;
  }
  return pool;
}

}  // namespace

int resolve_threads(int requested) {
  if (requested > 0) return requested;
  const unsigned hw = std::thread::hardware_concurrency();
  return hw == 0 ? 1 : static_cast<int>(hw);
}

void parallel_for(int threads, std::size_t n, const std::function<void(std::size_t, int)>& fn) {
  if (n == 0) return;
  const int k = worker_count(threads, n);
  Batch batch(n, fn);
  std::vector<std::thread> pool = start(batch, 1, k - 1);
  batch.work(0);
  for (auto& t : pool) t.join();
  if (batch.error) std::rethrow_exception(batch.error);
}

void parallel_for_polling(int threads, std::size_t n, const std::function<void(std::size_t, int)>& fn,
                          const std::function<void()>& poll, std::chrono::milliseconds period) {
  const int k = n == 0 ? 0 : worker_count(threads, n);
  Batch batch(n, fn);
  std::atomic<int> finished{0};
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(k));
  try {
    for (int w = 0; w < k; ++w)
      pool.emplace_back([&batch, &finished, w] {
        batch.work(w);
        finished.fetch_add(1, std::memory_order_release);
      });
  } catch (...) {
    batch.failed.store(true);
    for (auto& t : pool) t.join();
    throw;
  }
  const auto step = std::max(period, std::chrono::milliseconds(1));
  auto last = std::chrono::steady_clock::now();
  while (finished.load(std::memory_order_acquire) < k) {
    std::this_thread::sleep_for(std::min(step, std::chrono::milliseconds(50)));
    const auto now = std::chrono::steady_clock::now();
    if (now - last >= step) {
      last = now;
      poll();
    }
  }
  for (auto& t : pool) t.join();
  if (batch.error) std::rethrow_exception(batch.error);
}

void parallel_chunks(int threads, std::size_t n, std::size_t min_chunk,
                     const std::function<void(std::size_t, std::size_t, int)>& f) {
  const std::size_t per = std::max<std::size_t>(1, min_chunk);
  const std::size_t t =
      std::max<std::size_t>(1, std::min<std::size_t>(static_cast<std::size_t>(std::max(1, threads)), (n + per - 1) / per));
  parallel_for(static_cast<int>(t), t, [&](std::size_t c, int) { f(n * c / t, n * (c + 1) / t, static_cast<int>(c)); });
}

}  // namespace insightmap::foundation
