// foundation::parallel_for / parallel_chunks: every item once, and a worker's exception reaches the
// caller instead of terminating the process (issue 18: the ad-hoc pools it replaced called
// std::terminate when a worker threw).
#include "insightmap/foundation/parallel.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <stdexcept>
#include <thread>
#include <vector>

namespace fd = insightmap::foundation;

TEST(Parallel, RunsEveryItemOnceOnTheRequestedWorkers) {
  for (int threads : {1, 2, 4, 7}) {
    std::vector<std::atomic<int>> hits(1000);
    std::atomic<int> max_worker{0};
    fd::parallel_for(threads, hits.size(), [&](std::size_t i, int w) {
      hits[i].fetch_add(1);
      int m = max_worker.load();
      while (w > m && !max_worker.compare_exchange_weak(m, w)) {
      }
    });
    for (std::size_t i = 0; i < hits.size(); ++i) ASSERT_EQ(hits[i].load(), 1) << "item " << i << ", threads " << threads;
    EXPECT_LT(max_worker.load(), threads);
  }
}

TEST(Parallel, NoItemsCallsNothingAndFewerItemsThanThreadsUsesFewerWorkers) {
  bool called = false;
  fd::parallel_for(4, 0, [&](std::size_t, int) { called = true; });
  EXPECT_FALSE(called);
  std::atomic<int> max_worker{0};
  fd::parallel_for(8, 2, [&](std::size_t, int w) {
    if (w > max_worker.load()) max_worker = w;
  });
  EXPECT_LE(max_worker.load(), 1);
}

TEST(Parallel, AnExceptionOnAWorkerThreadReachesTheCaller) {
  // Item 5 throws; whichever thread runs it, the caller gets the exception with its message.
  for (int threads : {1, 2, 4}) {
    std::atomic<int> ran{0};
    try {
      fd::parallel_for(threads, 200, [&](std::size_t i, int) {
        ran.fetch_add(1);
        if (i == 5) throw std::invalid_argument("item 5 is bad");
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      });
      FAIL() << "no exception with " << threads << " threads";
    } catch (const std::invalid_argument& e) {
      EXPECT_STREQ(e.what(), "item 5 is bad");
    }
    // No new item starts once one has thrown: far fewer than 200 ran.
    EXPECT_LT(ran.load(), 100) << threads << " threads";
  }
}

TEST(Parallel, ThrowOnANewThreadNotOnlyTheCaller) {
  // Worker 0 is the calling thread; make only the others throw.
  try {
    fd::parallel_for(2, 64, [&](std::size_t, int w) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
      if (w != 0) throw std::runtime_error("worker thread failed");
    });
    FAIL() << "the worker thread's exception was lost";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "worker thread failed");
  }
}

TEST(Parallel, PollingRunsEveryItemAndPollsUntilDone) {
  std::atomic<int> items{0}, polls{0};
  fd::parallel_for_polling(2, 20, [&](std::size_t, int) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    items.fetch_add(1);
  }, [&] { polls.fetch_add(1); }, std::chrono::milliseconds(20));
  EXPECT_EQ(items.load(), 20);
  EXPECT_GE(polls.load(), 1);
  EXPECT_THROW(fd::parallel_for_polling(2, 4, [](std::size_t i, int) {
    if (i == 3) throw std::out_of_range("3");
  }, [] {}, std::chrono::milliseconds(5)), std::out_of_range);
}

TEST(Parallel, ChunksAreContiguousDeterministicAndCoverTheRange) {
  for (std::size_t n : {0, 1, 63, 64, 65, 1000}) {
    std::vector<std::pair<std::size_t, std::size_t>> got(8, {0, 0});
    std::atomic<int> chunks{0};
    fd::parallel_chunks(4, n, 64, [&](std::size_t b, std::size_t e, int c) {
      got[static_cast<std::size_t>(c)] = {b, e};
      chunks.fetch_add(1);
    });
    const std::size_t t = std::max<std::size_t>(1, std::min<std::size_t>(4, (n + 63) / 64));
    ASSERT_EQ(static_cast<std::size_t>(chunks.load()), t) << "n " << n;
    std::size_t next = 0;
    for (std::size_t c = 0; c < t; ++c) {
      EXPECT_EQ(got[c].first, next) << "n " << n << " chunk " << c;
      EXPECT_EQ(got[c].first, n * c / t);
      next = got[c].second;
    }
    EXPECT_EQ(next, n);
  }
  EXPECT_THROW(fd::parallel_chunks(2, 1000, 64, [](std::size_t b, std::size_t, int) {
    if (b > 0) throw std::logic_error("second chunk");
  }), std::logic_error);
}

TEST(Parallel, ResolveThreads) {
  EXPECT_EQ(fd::resolve_threads(3), 3);
  EXPECT_GE(fd::resolve_threads(0), 1);
  EXPECT_GE(fd::resolve_threads(-2), 1);
}
