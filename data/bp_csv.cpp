#include "data/bp_csv.hpp"

#include <array>
#include <cmath>
#include <fstream>
#include <stdexcept>

#include "base/error.hpp"
#include "data/csv.hpp"

namespace cvsid::data {

void BpReadOptions::validate() const {
  if (!std::isfinite(min_mmHg) || !std::isfinite(max_mmHg) || !(min_mmHg < max_mmHg)) {
    throw InputError("BpReadOptions: min_mmHg=" + shortest(min_mmHg) +
                                ", max_mmHg=" + shortest(max_mmHg) +
                                " must be finite with min_mmHg < max_mmHg");
  }
}

BpReadings parse_bp_readings(std::string_view text, std::string source,
                             const BpReadOptions& options) {
  options.validate();
  const CsvTable t = parse_csv(text, std::move(source));
  static constexpr std::array<CsvColumn, 3> kSpec{
      {{"time_s"}, {"sbp_mmHg"}, {"dbp_mmHg"}}};
  const auto col = t.match_columns(kSpec);
  const std::size_t ct = *col[0], cs = *col[1], cd = *col[2];
  if (t.row_count() == 0) t.fail_file("no data rows (need at least one reading)");

  const std::string range =
      shortest(options.min_mmHg) + "-" + shortest(options.max_mmHg) + " mmHg";
  BpReadings r;
  r.source = t.source();
  r.sbp_mmHg.resize(t.row_count());
  r.dbp_mmHg.resize(t.row_count());
  for (std::size_t i = 0; i < t.row_count(); ++i) {
    double s, d;
    if (options.allow_missing) {
      s = t.number_in_or_nan(i, cs, options.min_mmHg, options.max_mmHg, range);
      d = t.number_in_or_nan(i, cd, options.min_mmHg, options.max_mmHg, range);
      if (std::isnan(s) && std::isnan(d)) {
        t.fail(i, "no reading in this row (sbp_mmHg and dbp_mmHg both empty)");
      }
    } else {
      s = t.number_in(i, cs, options.min_mmHg, options.max_mmHg, range);
      d = t.number_in(i, cd, options.min_mmHg, options.max_mmHg, range);
    }
    if (s < d) {  // false when either is NaN: a half-measured row has nothing to compare
      t.fail(i, "SBP < DBP (sbp_mmHg=" + std::string(t.cell(i, cs)) +
                    ", dbp_mmHg=" + std::string(t.cell(i, cd)) + ")");
    }
    r.sbp_mmHg[i] = s;
    r.dbp_mmHg[i] = d;
  }
  // Times last: a bad pressure on a row is reported even when the times are also unsorted
  // further down; both are per-row messages, so either order is correct.
  r.time_s = t.increasing_column(ct);
  return r;
}

BpReadings read_bp_readings(const std::filesystem::path& path, const BpReadOptions& options) {
  options.validate();
  return parse_bp_readings(read_file_bytes(path), path.string(), options);
}

void write_bp_readings(const std::filesystem::path& path, const BpReadings& r) {
  // Columns of unequal length are the caller's bug, not the user's input: std::invalid_argument.
  if (r.sbp_mmHg.size() != r.time_s.size() || r.dbp_mmHg.size() != r.time_s.size()) {
    throw std::invalid_argument("write_bp_readings: time_s, sbp_mmHg, dbp_mmHg differ in length");
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) fail_file(path.string(), "cannot open file for writing");
  auto cell = [](double v) { return std::isnan(v) ? std::string() : shortest(v); };
  out << kBpReadingsColumns << '\n';
  for (std::size_t i = 0; i < r.time_s.size(); ++i) {
    out << shortest(r.time_s[i]) << ',' << cell(r.sbp_mmHg[i]) << ',' << cell(r.dbp_mmHg[i])
        << '\n';
  }
  out.close();
  if (!out) fail_write(path.string());
}

}  // namespace cvsid::data
