#include "data/instances.hpp"

#include "base/error.hpp"
#include "data/csv.hpp"

namespace cvsid::data {

InstanceTable read_instance_table(const std::filesystem::path& path) {
  const CsvTable t = read_csv(path);
  const auto& header = t.header();
  InstanceTable in;
  in.source = t.source();
  in.header_line = t.header_line();
  in.id_column = !header.empty() && header[0] == "instance_id";
  const std::size_t first = in.id_column ? 1 : 0;
  auto at = [&](std::size_t line, std::size_t col) { return t.source() + ":" + std::to_string(line) + ":" + std::to_string(col + 1); };
  for (std::size_t c = first; c < header.size(); ++c) {
    if (header[c] == "instance_id") throw InputError(at(t.header_line(), c) + ": instance_id must be the first column");
    in.columns.push_back(header[c]);
  }
  const std::size_t C = in.columns.size();
  in.values.reserve(t.row_count() * C);
  for (std::size_t r = 0; r < t.row_count(); ++r) {
    in.lines.push_back(t.line(r));
    in.ids.push_back(in.id_column ? std::string(t.cell(r, 0)) : std::to_string(r + 1));
    for (std::size_t c = first; c < header.size(); ++c) {
      try {
        in.values.push_back(t.number(r, c));
      } catch (const InputError& e) {  // CsvTable names "<file>:<line>: "; the batch file's messages also name the column
        const std::string head = t.source() + ":" + std::to_string(t.line(r)) + ": ", m = e.what();
        throw InputError(at(t.line(r), c) + ": " + (m.rfind(head, 0) == 0 ? m.substr(head.size()) : m));
      }
    }
  }
  return in;
}

}  // namespace cvsid::data
