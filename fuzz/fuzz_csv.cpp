// libFuzzer harness for the text readers of cvsid_data: the CSV tokenizer and every CSV schema
// (BP readings with and without missing cells, inputs, P_ref, cohort manifest) plus the UCI
// heart record tokenizer, all from memory. The only acceptable failure is cvsid::InputError:
// any other exception escapes and libFuzzer reports it, as it does sanitizer findings.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "base/error.hpp"
#include "data/bp_csv.hpp"
#include "data/cohort.hpp"
#include "data/csv.hpp"
#include "data/uci_heart.hpp"

using namespace cvsid::data;

namespace {

template <class F>
void expect_input_error_only(F&& f) {
  try {
    f();
  } catch (const cvsid::InputError&) {
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  expect_input_error_only([&] {
    // Every cell through every number accessor: the cell-level rules see arbitrary text.
    const CsvTable t = parse_csv(text, "fuzz.csv");
    for (std::size_t r = 0; r < t.row_count(); ++r) {
      for (std::size_t c = 0; c < t.column_count(); ++c) {
        expect_input_error_only([&] { t.number_or_nan(r, c); });
        expect_input_error_only([&] { t.number_in(r, c, 0, 300, "0-300"); });
      }
    }
    for (std::size_t c = 0; c < t.column_count(); ++c) {
      expect_input_error_only([&] { t.increasing_column(c); });
    }
  });
  expect_input_error_only([&] { parse_bp_readings(text, "fuzz.csv"); });
  expect_input_error_only([&] {
    BpReadOptions o;
    o.allow_missing = true;
    const BpReadings r = parse_bp_readings(text, "fuzz.csv", o);
    expect_input_error_only([&] { pref_from_readings(r, "map_mmHg"); });
  });
  expect_input_error_only([&] { parse_inputs(text, "fuzz.csv"); });
  expect_input_error_only([&] { parse_pref(text, "fuzz.csv"); });
  expect_input_error_only([&] { parse_cohort(text, "fuzz.csv", "base"); });
  expect_input_error_only([&] { parse_uci_records(text, "fuzz.data"); });
  return 0;
}
