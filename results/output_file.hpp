// cvsid::results::Output — how a command replaces its --out file without ever losing results.
//
// Rules (base/output_target.hpp, which the CSV outputs of `cvsid import` share; checked by the
// constructor, before anything on disk is touched):
// - An exclusive lock (flock on "<out>.lock", beside the target) is held for the Output's
//   lifetime; a second run writing the same target is refused at once (InputError), and the
//   file the first run is writing is left alone.
// - A symbolic link as --out is followed: the file it points to is the target (the link stays).
// - The target may not be one of the run's input files (same device and inode), nor a directory
//   or other non-regular file.
// - An existing target is replaced only if it is a cvsid results file holding the command's
//   top-level group (e.g. "/simulation"); anything else needs force (--force).
// Writing: create() makes the file under a temporary name in the target's directory (so the
// rename stays on one file system); commit() closes it, fsyncs it and renames it onto the
// target. Until commit the previous target is untouched; an Output destroyed without commit
// (an exception, a write error) removes its temporary file. Kind::Incremental uses the fixed
// name "<out>.part" instead and keeps it on failure: it is the state `--resume` continues from
// (resume()).
#pragma once
#include <string>
#include <string_view>
#include <vector>

#include "base/output_target.hpp"
#include "results/h5file.hpp"

namespace cvsid::results {

struct OutputSpec {
  std::string path;                 // --out as given
  std::string group;                // top-level group of the command, e.g. "/simulation"
  std::vector<std::string> inputs;  // every file the run reads (missing ones are ignored)
  bool force = false;               // --force: replace a file that is not ours
  enum class Kind { Whole, Incremental } kind = Kind::Whole;
};

class Output {
 public:
  explicit Output(OutputSpec spec);  // locks and checks; throws InputError
  ~Output();                         // uncommitted: removes the temporary file (not "<out>.part")

  const std::string& target() const { return target_.target(); }  // the resolved --out
  const std::string& temp() const { return target_.temp(); }      // where create() writes
  bool has_part() const { return target_.has_part(); }           // Incremental: a run to resume

  File create(const RootInfo& info);  // File::create(temp())
  File resume();                      // Incremental: File::open(temp(), ReadWrite)
  // Closes f (which must be the file of create()/resume()), fsyncs it and renames it onto
  // target(). Throws LibraryError naming the file if any step fails; the target is then unchanged.
  void commit(File& f);

 private:
  OutputTarget target_;  // the rules above (base/output_target.hpp, shared with the CSV outputs)
};

}  // namespace cvsid::results
