// `cvsid import wfdb --signals OUT.h5` (cli/cmd_import.cpp) and cvsid.read_wfdb (python/src/wfdb.cpp): a decoded WFDB record and the beats
// judged on its pressure channel as results/record_io.hpp's plain table (/record of
// docs/schema.md). The table borrows the record's samples: keep the record alive until written.
#pragma once
#include <string>

#include "data/abp_beats.hpp"
#include "data/wfdb.hpp"
#include "results/record_io.hpp"

namespace cvsid::cli {

// The channel whose beats a signals file holds: `channel` if given (InputError if the record has
// no such signal), else the default pressure channel when the record has one in mmHg, else ""
// (signals only: a record without arterial pressure is still worth looking at).
std::string signals_channel(const data::WfdbRecord& r, const std::string& channel);

// beats: nullptr = none analysed; channel: the signal they were detected on.
results::RecordTable record_table(const data::WfdbRecord& r, const data::BeatSeries* beats, const std::string& channel);

// The `config` root attribute of a signals file: record, channel and the beat rules, key = value.
std::string record_config(const std::string& record, const std::string& channel, const data::BeatOptions& o);

}  // namespace cvsid::cli
