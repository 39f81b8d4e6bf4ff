// InstanceTable: named parameter values of many instances, a plain table that data/ reads
// (data/instances.hpp) and core/ turns into parameter vectors (core/params.hpp instance_params).
#pragma once
#include <cstddef>
#include <string>
#include <vector>

namespace cvsid {

// Named parameter values of many instances, one row each: a `simulate --batch` CSV
// (data/instances.hpp) or cvsid.simulate_batch's table.
struct InstanceTable {
  std::string source;                // the file, or e.g. "params_table": first part of every message
  std::vector<std::string> ids;      // (N) instance ids
  std::vector<std::string> columns;  // (C) parameter names
  std::vector<double> values;        // (N, C) row-major
  // From a file: the line of each row (N) and of the header, and whether column 1 is the id
  // (messages name "<source>:<line>:<column>"). Empty lines: rows are named by index,
  // "<source> row <r> (<id>)".
  std::vector<std::size_t> lines;
  std::size_t header_line = 0;
  bool id_column = false;
};

}  // namespace cvsid
