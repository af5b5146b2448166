#include "parallel.hpp"

#include <atomic>
#include <condition_variable>
#include <deque>
#include <exception>
#include <memory>
#include <mutex>
#include <vector>

namespace featurebooster::detail {
namespace {

// One parallel_for: indices are claimed from `next`; `active` counts the threads inside
// work(), so the caller can wait for exactly those that may still touch `f`.
struct Job {
  Job(std::size_t count, const std::function<void(std::size_t)>* body) : n(count), f(body) {}

  void work() {
    ++active;
    for (std::size_t i = next++; i < n; i = next++) {
      try {
        (*f)(i);
      } catch (...) {
        const std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next = n;
      }
    }
    --active;
  }

  const std::size_t n;
  const std::function<void(std::size_t)>* f;  // valid while the caller waits
  std::atomic<std::size_t> next{0};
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
      {
        std::unique_lock<std::mutex> lock(mutex_);
        wake_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
        if (queue_.empty()) return;  // stopping
        job = std::move(queue_.front());
        queue_.pop_front();
      }
      job->work();
    }
  }

  std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<std::shared_ptr<Job>> queue_;
  std::vector<std::thread> workers_;
  bool stopping_ = false;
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
  const auto job = std::make_shared<Job>(n, &f);
  pool().help(job, count - 1);
  job->work();
  // Helpers that start from now on find no index left and never call f.
  while (job->active.load() > 0) std::this_thread::yield();
  if (job->error) std::rethrow_exception(job->error);
}

}  // namespace featurebooster::detail
