// The metric table of the tuning study (studies/tuning.hpp lists the metrics): shared by the
// config reader (constraint and objective names), the evaluation and the optimisation.
// Internal to cvsid_studies.
#pragma once
#include <string_view>

#include "base/format.hpp"

namespace cvsid::studies::tune {

inline constexpr const char* kMetrics[] = {"rms_error_mmHg", "max_error_mmHg", "steady_state_error",
                                           "overshoot_pct",  "peak_u_mmHg",    "settling_time_s"};
enum Metric { RMS, MAXERR, SSE, OVERSHOOT, PEAK_U, SETTLING, NQ };

// Index of a metric name in kMetrics, -1 if none.
inline int metric_index(std::string_view name) {
  for (int q = 0; q < NQ; ++q)
    if (name == kMetrics[q]) return q;
  return -1;
}

}  // namespace cvsid::studies::tune
