// Writing files so that nothing is lost: a temporary name in the same folder, then a rename.
#pragma once
#include <functional>
#include <ostream>
#include <string>

namespace superpose::io {

// Writes `path` by calling write(stream) on a temporary file beside it, checking every write,
// flushing, and renaming it into place. On any failure the temporary is removed, `path` is left as
// it was, and IoError names the file and the reason (e.g. "No space left on device").
void write_file_atomic(const std::string& path, const std::function<void(std::ostream&)>& write);

// Same for a ready buffer.
void write_text_atomic(const std::string& path, const std::string& content);

// Reads a whole file; IoError naming it when it cannot be opened or read.
std::string read_file(const std::string& path);

// Creates a folder and its parents; IoError when it cannot (naming the folder and the reason).
void make_directories(const std::string& path);

// A folder written in full under a temporary name beside `final_path` and swapped into place by
// commit(): the previous content of final_path survives any failure before commit(), and a
// partial output is never left looking complete. If not committed, the destructor removes the
// staging folder.
class StagedDirectory {
 public:
  explicit StagedDirectory(std::string final_path);
  ~StagedDirectory();
  StagedDirectory(const StagedDirectory&) = delete;
  StagedDirectory& operator=(const StagedDirectory&) = delete;

  const std::string& path() const { return staging_; }       // write here
  const std::string& final_path() const { return final_; }
  // Atomically replaces final_path with the staged folder (the old one is moved aside and removed).
  void commit();

 private:
  std::string final_;
  std::string staging_;
  bool committed_ = false;
};

}  // namespace superpose::io
