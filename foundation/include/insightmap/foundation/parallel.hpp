#pragma once
// The one way project code runs a batch of work on several threads (the TSDF, the renderer, view
// selection, the corpus builder and the evaluation harness all go through it).
//
// Promise: an exception thrown by the work on ANY thread reaches the caller. Once a call has thrown,
// no further items are started; the threads already running finish their current item; every thread
// is joined; then the FIRST exception (in time) is rethrown on the calling thread and the others are
// dropped. Nothing terminates the process, and no thread outlives the call.
#include <chrono>
#include <cstddef>
#include <functional>

namespace insightmap::foundation {

// `requested` > 0 as is; otherwise std::thread::hardware_concurrency() (1 where it reports 0).
int resolve_threads(int requested);

// Calls fn(i, worker) once for every i in [0, n). Items are claimed in increasing order by
// min(threads, n) workers; worker 0 is the calling thread, workers 1.. are new threads, so per-worker
// state may be indexed by `worker` (always < max(1, min(threads, n))). threads < 1 counts as 1.
void parallel_for(int threads, std::size_t n, const std::function<void(std::size_t i, int worker)>& fn);

// As parallel_for, but every worker is a new thread and the calling thread calls poll() every
// `period` until they are done (progress reports). poll must not throw.
void parallel_for_polling(int threads, std::size_t n, const std::function<void(std::size_t i, int worker)>& fn,
                          const std::function<void()>& poll, std::chrono::milliseconds period);

// Cuts [0, n) into t = max(1, min(threads, ceil(n / min_chunk))) contiguous chunks, chunk c being
// [n*c/t, n*(c+1)/t), and calls f(begin, end, c) for each, one chunk per worker. Chunks depend on
// (n, threads, min_chunk) alone, so results merged in chunk order are deterministic.
void parallel_chunks(int threads, std::size_t n, std::size_t min_chunk,
                     const std::function<void(std::size_t begin, std::size_t end, int chunk)>& f);

}  // namespace insightmap::foundation
