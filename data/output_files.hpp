// The CSV files one `cvsid import` run writes, replaced together when all are complete: each
// under base/output_target.hpp's rules (the ones results::Output applies to HDF5 outputs), so
//   - the lock of the first file staged with lock = true (e.g. a cohort's patients.csv) is
//     taken before anything is read or written, and a second import into it is refused;
//   - no output may be one of the run's inputs, a directory, a FIFO or a device;
//   - an existing file is replaced only if it is a CSV of the same kind (its header, after any
//     '#' comment lines, is `header`, optionally followed by further columns) unless force;
//   - every file is written under a temporary name beside it; commit() renames them all onto
//     their targets; an OutputFiles destroyed without commit removes its temporary files, so a
//     failed import leaves the previous files exactly as they were.
// Not thread-safe.
#pragma once
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "base/output_target.hpp"

namespace cvsid::data {

class OutputFiles {
 public:
  OutputFiles(std::vector<std::string> inputs, bool force) : inputs_(std::move(inputs)), force_(force) {}
  // Checks `path` (InputError naming it and the rule) and returns the temporary path to write it to.
  std::filesystem::path stage(const std::filesystem::path& path, const std::string& header, bool lock = false);
  // Renames every staged file onto its target, the last staged first: the first (the manifest
  // that holds the lock and names the others) is replaced last.
  void commit();
  void commit_one(const std::filesystem::path& path);  // only `path` (e.g. the report of a failed import)

 private:
  std::vector<std::string> inputs_;
  bool force_;
  std::vector<std::unique_ptr<OutputTarget>> files_;
};

// "" if the CSV at `path` has the header `header` (after '#' comment lines; more columns may
// follow), else why not: the ownership rule of a CSV output of that kind.
std::string not_csv_of_kind(const std::string& path, const std::string& header);

}  // namespace cvsid::data
