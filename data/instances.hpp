// The instances of `cvsid simulate --batch FILE.csv`: one row per instance, an optional first
// column instance_id (default: the row number, from 1), then any of the model's parameter names
// (docs/model.md), e.g.
//   instance_id,K_Sao,R_Sar
//   base,4.44e8,1.267e8
// Read into an InstanceTable (base/instance_table.hpp); core/params.hpp instance_params checks the names and values
// against the model's table. InputError "<file>:<line>:<column>: <rule>" for a misplaced
// instance_id column or a cell that is not a number (csv.hpp's rules otherwise).
#pragma once
#include <filesystem>

#include "base/instance_table.hpp"

namespace cvsid::data {

InstanceTable read_instance_table(const std::filesystem::path& path);

}  // namespace cvsid::data
