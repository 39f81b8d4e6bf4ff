// results/output_file.hpp: base/output_target.hpp's rules with the HDF5 ownership test.
#include "results/output_file.hpp"

#include <stdexcept>

#include "base/error.hpp"

namespace cvsid::results {

namespace {

OutputRules rules_of(OutputSpec spec) {
  OutputRules r{std::move(spec.path), std::move(spec.inputs), spec.force, {},
                spec.kind == OutputSpec::Kind::Incremental ? OutputRules::Kind::Incremental : OutputRules::Kind::Whole};
  r.not_ours = [group = std::move(spec.group)](const std::string& target) -> std::string {
    try {
      const File f = File::open(target, Mode::ReadOnly);
      return f.exists(group) ? "" : "a cvsid results file without " + group + " (written by another command)";
    } catch (const InputError& e) {
      return "not a cvsid results file (" + std::string(e.what()) + ")";
    }
  };
  return r;
}

}  // namespace

Output::Output(OutputSpec spec) : target_(rules_of(std::move(spec))) {}

Output::~Output() = default;

File Output::create(const RootInfo& info) { return File::create(temp(), info); }

File Output::resume() { return File::open(temp(), Mode::ReadWrite); }

void Output::commit(File& f) {
  if (f.path() != temp()) throw std::logic_error(f.path() + ": not the file of this Output (" + temp() + ")");
  f.close();
  target_.commit();
}

}  // namespace cvsid::results
