#include "fitting/warm_start.hpp"

#include <algorithm>
#include <cmath>

namespace cvsid::fitting {

std::vector<std::vector<std::size_t>> pilot_phases(const std::vector<std::size_t>& pending, std::size_t pilots) {
  if (pilots == 0) return {pending};
  std::vector<std::vector<std::size_t>> phases(2);
  for (std::size_t i : pending) phases[i < pilots ? 0 : 1].push_back(i);
  return phases;
}

std::optional<std::vector<double>> pilot_start(std::vector<double> p0, const std::vector<int>& free,
                                               const std::vector<double>& estimate,
                                               const std::vector<std::int64_t>& status, std::size_t pilots) {
  const std::size_t P = free.size();
  std::vector<std::size_t> rows;
  for (std::size_t i = 0; i < pilots && i < status.size() && (i + 1) * P <= estimate.size(); ++i) {
    bool finite = status[i] == 0;
    for (std::size_t j = 0; j < P; ++j) finite = finite && std::isfinite(estimate[i * P + j]);
    if (finite) rows.push_back(i);
  }
  if (rows.empty() || P == 0) return std::nullopt;
  for (std::size_t j = 0; j < P; ++j) {
    std::vector<double> v;
    for (std::size_t i : rows) v.push_back(estimate[i * P + j]);
    std::sort(v.begin(), v.end());
    const std::size_t m = v.size() / 2;
    p0[static_cast<std::size_t>(free[j])] = v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
  }
  return p0;
}

std::string warm_start_text(std::size_t pilots) { return pilots == 0 ? "none" : "pilot:" + std::to_string(pilots); }

}  // namespace cvsid::fitting
