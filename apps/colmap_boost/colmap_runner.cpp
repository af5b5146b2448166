#include "colmap_runner.hpp"

#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <featurebooster/error.hpp>
#include <fstream>
#include <sstream>

namespace {

std::string read_all(const std::string& path) {
  std::ifstream in(path);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string tail_lines(const std::string& text, int lines) {
  std::size_t pos = text.size();
  for (int i = 0; i <= lines && pos != std::string::npos && pos > 0; ++i) {
    pos = text.rfind('\n', pos - 1);
  }
  std::string tail = pos == std::string::npos ? text : text.substr(pos + 1);
  // Errors stay one line: the log keeps the full output.
  for (char& c : tail) c = c == '\n' ? '|' : c;
  return tail;
}

}  // namespace

std::vector<std::string> split_args(const std::string& text) {
  std::istringstream in(text);
  std::vector<std::string> out;
  for (std::string word; in >> word;) out.push_back(word);
  return out;
}

std::string run_colmap(const ColmapRun& run, const std::string& verb,
                       const std::vector<std::string>& args) {
  const std::string capture = run.log_path + ".last";
  std::vector<std::string> argv_strings = {run.executable, verb};
  argv_strings.insert(argv_strings.end(), args.begin(), args.end());
  std::vector<char*> argv;
  argv.reserve(argv_strings.size() + 1);
  for (auto& s : argv_strings) argv.push_back(s.data());
  argv.push_back(nullptr);

  const pid_t pid = fork();
  if (pid < 0) throw featurebooster::Error("cannot start colmap (fork failed)");
  if (pid == 0) {
    const int fd = open(capture.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
      dup2(fd, STDOUT_FILENO);
      dup2(fd, STDERR_FILENO);
      close(fd);
    }
    setenv("QT_QPA_PLATFORM", "offscreen", 0);  // headless
    execvp(argv[0], argv.data());
    _exit(127);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  std::string output = read_all(capture);
  std::remove(capture.c_str());
  {
    std::ofstream log(run.log_path, std::ios::app);
    log << "$ " << run.executable << ' ' << verb;
    for (const auto& a : args) log << ' ' << a;
    log << '\n' << output << '\n';
  }
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) {
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    throw featurebooster::Error(
        code == 127 ? "cannot run '" + run.executable + "' (is COLMAP installed? set COLMAP_EXE)"
                    : "colmap " + verb + " failed (exit " + std::to_string(code) + "); see " +
                          run.log_path + ": " + tail_lines(output, 3));
  }
  return output;
}

ColmapRun colmap_run_logging_to(const std::string& log_path) {
  ColmapRun run;
  if (const char* exe = std::getenv("COLMAP_EXE")) run.executable = exe;
  run.log_path = log_path;
  return run;
}

void verify_matches_with_colmap(const ColmapRun& run, const std::string& database_path,
                                const std::vector<std::pair<std::string, std::string>>& pairs,
                                int num_threads, const std::vector<std::string>& extra_args) {
  const std::string list = database_path + ".verify-pairs.txt";
  {
    std::ofstream out(list);
    for (const auto& [a, b] : pairs) out << a << ' ' << b << '\n';
    if (!out) throw featurebooster::Error("cannot write '" + list + "'");
  }
  std::vector<std::string> args = {"--database_path",
                                   database_path,
                                   "--match_list_path",
                                   list,
                                   "--match_type",
                                   "pairs",
                                   "--SiftMatching.use_gpu",
                                   "0",
                                   "--SiftMatching.num_threads",
                                   std::to_string(num_threads)};
  args.insert(args.end(), extra_args.begin(), extra_args.end());
  try {
    run_colmap(run, "matches_importer", args);
  } catch (...) {
    std::remove(list.c_str());
    throw;
  }
  std::remove(list.c_str());
}
