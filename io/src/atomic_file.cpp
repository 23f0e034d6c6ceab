#include "superpose/io/atomic_file.hpp"

#include "superpose/mesh/errors.hpp"

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <unistd.h>

namespace fs = std::filesystem;

namespace superpose::io {
namespace {
std::string temp_name(const std::string& path) {
  static std::atomic<int> counter{0};  // files are written from several threads
  return path + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter.fetch_add(1));
}
std::string errno_text() { return std::strerror(errno); }
}  // namespace

void write_file_atomic(const std::string& path, const std::function<void(std::ostream&)>& write) {
  const std::string tmp = temp_name(path);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw IoError(path + ": cannot create file (" + errno_text() + ")");
    try {
      write(out);
    } catch (...) {
      out.close();
      std::remove(tmp.c_str());
      throw;
    }
    out.flush();
    if (!out) {
      const std::string why = errno_text();
      out.close();
      std::remove(tmp.c_str());
      throw IoError(path + ": write failed (" + why + ")");
    }
    out.close();
    if (out.fail()) {
      const std::string why = errno_text();
      std::remove(tmp.c_str());
      throw IoError(path + ": write failed on close (" + why + ")");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = errno_text();
    std::remove(tmp.c_str());
    throw IoError(path + ": cannot rename temporary file into place (" + why + ")");
  }
}

void write_text_atomic(const std::string& path, const std::string& content) {
  write_file_atomic(path, [&](std::ostream& o) { o.write(content.data(), static_cast<std::streamsize>(content.size())); });
}

std::string read_file(const std::string& path) {
  std::error_code ec;
  if (fs::is_directory(path, ec)) throw IoError(path + ": is a folder, expected a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw IoError(path + ": cannot open (" + errno_text() + ")");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) throw IoError(path + ": read failed");
  return ss.str();
}

void make_directories(const std::string& path) {
  std::error_code ec;
  fs::create_directories(path, ec);
  if (ec) throw IoError(path + ": cannot create folder (" + ec.message() + ")");
  if (!fs::is_directory(path, ec)) throw IoError(path + ": exists and is not a folder");
}

StagedDirectory::StagedDirectory(std::string final_path) : final_(std::move(final_path)) {
  while (final_.size() > 1 && final_.back() == '/') final_.pop_back();
  const fs::path f(final_);
  const fs::path parent = f.has_parent_path() ? f.parent_path() : fs::path(".");
  make_directories(parent.string());
  staging_ = (parent / ("." + f.filename().string() + ".partial-" + std::to_string(::getpid()))).string();
  std::error_code ec;
  fs::remove_all(staging_, ec);
  fs::create_directory(staging_, ec);
  if (ec) throw IoError(final_ + ": cannot create output folder beside it (" + ec.message() + ")");
  // Probe that the folder is really writable (root ignores permission bits; a read-only file system does not).
  const std::string probe = staging_ + "/.probe";
  std::ofstream p(probe);
  if (!p) {
    fs::remove_all(staging_, ec);
    throw IoError(final_ + ": output folder is not writable (" + errno_text() + ")");
  }
  p.close();
  fs::remove(probe, ec);
}

StagedDirectory::~StagedDirectory() {
  if (!committed_) {
    std::error_code ec;
    fs::remove_all(staging_, ec);
  }
}

void StagedDirectory::commit() {
  std::error_code ec;
  const std::string old = staging_ + ".old";
  fs::remove_all(old, ec);
  const bool had_old = fs::exists(final_, ec);
  if (had_old) {
    fs::rename(final_, old, ec);
    if (ec) throw IoError(final_ + ": cannot move the previous output aside (" + ec.message() + ")");
  }
  fs::rename(staging_, final_, ec);
  if (ec) {
    const std::string why = ec.message();
    if (had_old) fs::rename(old, final_, ec);
    throw IoError(final_ + ": cannot move the new output into place (" + why + ")");
  }
  committed_ = true;
  if (had_old) fs::remove_all(old, ec);
}

}  // namespace superpose::io
