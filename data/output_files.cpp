#include "data/output_files.hpp"

#include <fstream>

namespace cvsid::data {

std::string not_csv_of_kind(const std::string& path, const std::string& header) {
  std::ifstream in(path, std::ios::binary);
  std::string line;
  for (int k = 0; k < 1000 && std::getline(in, line); ++k) {  // a few comment lines at most
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (!line.empty() && line[0] == '#') continue;
    if (line == header || line.rfind(header + ",", 0) == 0) return "";
    std::string shown = line.substr(0, 60);  // printable, for a one-line message (e.g. an HDF5 file)
    for (char& ch : shown)
      if (static_cast<unsigned char>(ch) < 32 || static_cast<unsigned char>(ch) > 126) ch = '?';
    return "not a cvsid import output of this kind (header '" + shown + "', expected '" + header + "')";
  }
  return "not a cvsid import output of this kind (no header '" + header + "')";
}

std::filesystem::path OutputFiles::stage(const std::filesystem::path& path, const std::string& header, bool lock) {
  OutputRules r{path.string(), inputs_, force_, [header](const std::string& t) { return not_csv_of_kind(t, header); }};
  r.lock = lock;
  files_.push_back(std::make_unique<OutputTarget>(std::move(r)));
  return files_.back()->temp();
}

void OutputFiles::commit() {
  for (auto f = files_.rbegin(); f != files_.rend(); ++f) (*f)->commit();
}

void OutputFiles::commit_one(const std::filesystem::path& path) {
  for (auto& f : files_)
    if (f->target() == path.string()) f->commit();
}

}  // namespace cvsid::data
