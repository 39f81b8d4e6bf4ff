// Strict CSV tokenizer shared by every cvsid reader.
//
// Accepted dialect (what recorded-data files written by people and by pandas/R/Excel look like):
//   - fields separated by ','; one record a line; '\n' or "\r\n" line ends (a trailing '\r' is
//     dropped; a '\r' anywhere else is an error);
//   - a UTF-8 byte-order mark at the start is skipped;
//   - lines whose first non-blank character is '#' are comments, anywhere in the file;
//     blank lines are ignored;
//   - the first non-comment line is the header (required): unique, non-empty column names;
//   - spaces/tabs around a field are trimmed; a field may be double-quoted (RFC 4180, "" for a
//     quote) but may not span lines;
//   - every data row has exactly as many fields as the header.
// Everything else is an error. Every error is a cvsid::InputError whose message is one line
//   "<source>:<line>: <rule broken>"       (or "<source>: <rule>" for whole-file problems)
// where <source> is the name the caller gave (normally the path as passed in).
//
// Detected whole-file problems: empty file, file with no header, binary content (NUL bytes,
// control characters other than tab/CR/LF, invalid UTF-8 -> "file looks binary").
// Cell-level checks live in CsvTable: non-numeric cells, NaN/inf (as text or by overflow), empty
// cells where a value is required, values outside a range.
//
// Thread-safety: all functions are reentrant; a CsvTable is an immutable value.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "base/format.hpp"

namespace cvsid::data {

// Throws cvsid::InputError("<source>:<line>: <what>").
[[noreturn]] void fail_at(std::string_view source, std::size_t line, std::string_view what);
// Throws cvsid::InputError("<source>: <what>") for problems that have no single line.
[[noreturn]] void fail_file(std::string_view source, std::string_view what);
// Throws cvsid::LibraryError("<path>: write error (<errno text>)"): a failed write of an output
// (a full disk, a file size limit) is an I/O failure (exit 3), not bad input.
[[noreturn]] void fail_write(std::string_view path);

// Whole file as bytes; InputError "<path>: cannot open file (<reason>)" if it cannot be read.
std::string read_file_bytes(const std::filesystem::path& path);

// If `text` is not plain UTF-8 text (NUL byte, C0 control other than \t \r \n, DEL, or an invalid
// UTF-8 sequence), returns the byte offset of the first offending byte.
std::optional<std::size_t> find_binary_byte(std::string_view text);

// Numbers written to CSV files: shortest(v) of base/format.hpp (reads back as exactly v);
// "nan"/"inf" never occur in files we write because writers validate first.

// `s` as a CSV field that parse_csv reads back as exactly `s`: quoted (with "" for quotes) when it
// holds a comma or quote or starts/ends with a blank, else unchanged. `s` must not hold newlines.
std::string csv_quote(std::string_view s);

// One entry of a fixed schema: a column name and whether it must be present.
struct CsvColumn {
  std::string_view name;
  bool required = true;
};

// A parsed CSV file: header plus rows of trimmed, unquoted text cells. Rows are 0-based indices;
// line(row) is the 1-based line of the file the row came from (for messages).
class CsvTable {
 public:
  CsvTable() = default;

  const std::string& source() const noexcept { return source_; }
  const std::vector<std::string>& header() const noexcept { return header_; }
  std::size_t header_line() const noexcept { return header_line_; }
  std::size_t row_count() const noexcept { return lines_.size(); }
  std::size_t column_count() const noexcept { return header_.size(); }
  std::size_t line(std::size_t row) const { return lines_.at(row); }
  std::string_view cell(std::size_t row, std::size_t col) const;

  // Matches the header against a fixed schema. Returns, per spec entry, the column index (nullopt
  // for an absent optional column). Throws "<source>:<header line>: ..." naming missing columns,
  // unexpected columns and the expected set, e.g.
  //   "bp.csv:1: missing column dbp_mmHg, unexpected column 'dbp' (expected time_s,sbp_mmHg,dbp_mmHg)".
  // Column order is free; names are case-sensitive (a case-only mismatch gets a hint).
  // With `extra` non-null, columns outside the schema are accepted and their indices appended
  // to *extra (header order), except one whose name differs from a schema column only in case:
  // that is a typo, refused with the hint.
  std::vector<std::optional<std::size_t>> match_columns(std::span<const CsvColumn> spec,
                                                        std::vector<std::size_t>* extra = nullptr) const;

  // The cell as a finite double. Errors: empty cell, non-numeric text, NaN/inf text, overflow.
  double number(std::size_t row, std::size_t col) const;
  // As number(), but an empty cell gives NaN (= "not measured").
  double number_or_nan(std::size_t row, std::size_t col) const;
  // number() plus lo <= value <= hi; the error reads "<col>=<cell text> is outside <range_text>",
  // e.g. range_text "0-300 mmHg".
  double number_in(std::size_t row, std::size_t col, double lo, double hi,
                   std::string_view range_text) const;
  // As number_in(), but an empty cell gives NaN.
  double number_in_or_nan(std::size_t row, std::size_t col, double lo, double hi,
                          std::string_view range_text) const;
  // A whole time column that must be strictly increasing. A repeated value is reported as
  // "duplicate time_s=30 (also at line 4)", a decrease as
  // "time_s=20 is before time_s=30 at line 4: times must be strictly increasing".
  std::vector<double> increasing_column(std::size_t col) const;

  // Throws "<source>:<line of row>: <what>".
  [[noreturn]] void fail(std::size_t row, std::string_view what) const;
  // Throws "<source>: <what>" (e.g. "no data rows").
  [[noreturn]] void fail_file(std::string_view what) const;

 private:
  friend CsvTable parse_csv(std::string_view text, std::string source);
  std::string source_;
  std::vector<std::string> header_;
  std::size_t header_line_ = 0;
  std::vector<std::string> cells_;  // row-major, row_count() x column_count()
  std::vector<std::size_t> lines_;
};

// Tokenizes `text` (the file's bytes); `source` names the file in messages.
CsvTable parse_csv(std::string_view text, std::string source);
// read_file_bytes + parse_csv with source = path.string().
CsvTable read_csv(const std::filesystem::path& path);

}  // namespace cvsid::data
