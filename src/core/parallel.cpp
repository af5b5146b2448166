#include "parallel.hpp"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <memory>
#include <mutex>
#include <vector>

namespace featurebooster::detail {
namespace {

// One parallel_for. Participant p (the caller is 0) first runs its own contiguous share of the
// indices, so that a phase after phase over the same rows finds them in its core's cache, then
// takes whatever is left of the others' shares (a helper that starts late, or never, because
// the pool is busy). `active` counts the threads inside work(), so the caller waits for exactly
// those that may still touch `f`.
struct Job {
  Job(std::size_t count, std::size_t participants, const std::function<void(std::size_t)>* body)
      : n(count), shares(participants), f(body), claimed(count) {}

  void work(std::size_t participant) {
    ++active;
    const std::size_t first = participant * n / shares;
    const std::size_t last = (participant + 1) * n / shares;
    for (std::size_t i = first; i < last; ++i) run(i);
    for (std::size_t k = 1; k < n; ++k) run((last + k - 1) % n);
    --active;
  }

  void run(std::size_t i) {
    if (stopped.load() || claimed[i].exchange(true)) return;
    try {
      (*f)(i);
    } catch (...) {
      const std::lock_guard<std::mutex> lock(error_mutex);
      if (!error) error = std::current_exception();
      stopped = true;
    }
  }

  const std::size_t n, shares;
  const std::function<void(std::size_t)>* f;  // valid while the caller waits
  std::vector<std::atomic<bool>> claimed;
  std::atomic<bool> stopped{false};
  std::atomic<std::size_t> next_participant{1};
  std::atomic<int> active{0};
  std::mutex error_mutex;
  std::exception_ptr error;
};

class ThreadPool {
 public:
  ThreadPool() = default;
  ThreadPool(const ThreadPool&) = delete;
  ThreadPool& operator=(const ThreadPool&) = delete;
  ~ThreadPool() {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      stopping_ = true;
    }
    wake_.notify_all();
    for (auto& t : workers_) t.join();
  }

  // Queues `helpers` runs of job->work(), with at least that many threads to take them.
  void help(const std::shared_ptr<Job>& job, std::size_t helpers) {
    {
      const std::lock_guard<std::mutex> lock(mutex_);
      while (workers_.size() < helpers) workers_.emplace_back([this] { serve(); });
      for (std::size_t h = 0; h < helpers; ++h) queue_.push_back(job);
      queued_ += helpers;
    }
    if (helpers == 1) {
      wake_.notify_one();
    } else {
      wake_.notify_all();
    }
  }

 private:
  void serve() {
    for (;;) {
      std::shared_ptr<Job> job;
      // A boost's phases follow each other within microseconds: waiting briefly for the next
      // one is cheaper than sleeping and being woken by the kernel.
      const auto until = std::chrono::steady_clock::now() + std::chrono::microseconds(200);
      while (queued_.load() == 0 && std::chrono::steady_clock::now() < until) {
        std::this_thread::yield();
      }
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
        if (queue_.empty()) return;  // stopping
        job = std::move(queue_.front());
        queue_.pop_front();
        --queued_;
      }
      job->work(job->next_participant++);
    }
  }

  std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<std::shared_ptr<Job>> queue_;
  std::vector<std::thread> workers_;
  bool stopping_ = false;
  std::atomic<std::size_t> queued_{0};  // queue_.size(), readable without the lock
};

ThreadPool& pool() {
  static ThreadPool instance;
  return instance;
}

}  // namespace

void parallel_for(std::size_t n, int threads, const std::function<void(std::size_t)>& f) {
  const auto count = std::min<std::size_t>(static_cast<std::size_t>(resolve_threads(threads)), n);
  if (count <= 1) {
    for (std::size_t i = 0; i < n; ++i) f(i);
    return;
  }
  const auto job = std::make_shared<Job>(n, count, &f);
  pool().help(job, count - 1);
  job->work(0);
  // Every index is claimed: helpers that start from now on never call f.
  while (job->active.load() > 0) std::this_thread::yield();
  if (job->error) std::rethrow_exception(job->error);
}

}  // namespace featurebooster::detail
