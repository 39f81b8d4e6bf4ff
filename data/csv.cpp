#include "data/csv.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <system_error>

#include "base/error.hpp"
#include "base/limits.hpp"

namespace cvsid::data {

namespace {

bool is_blank(char c) { return c == ' ' || c == '\t'; }

std::string_view trim(std::string_view s) {
  while (!s.empty() && is_blank(s.front())) s.remove_prefix(1);
  while (!s.empty() && is_blank(s.back())) s.remove_suffix(1);
  return s;
}

// Cell text for a message: cut long cells (at a UTF-8 boundary) so the message stays readable.
// A cell or header name as a message quotes it: names and numbers as they are (cut at 40
// characters); anything else — a line of /etc/passwd that a manifest named as measurements,
// binary bytes — is described, never echoed: a message must not carry a file's contents.
std::string shown(std::string_view s) {
  constexpr std::size_t kMax = 40;
  const bool name_like = std::all_of(s.begin(), s.end(), [](char ch) {
    const auto u = static_cast<unsigned char>(ch);
    return std::isalnum(u) || u >= 0x80 || (ch != 0 && std::strchr(" _.+-%()[]#", ch) != nullptr);
  });
  if (!name_like) {
    std::string described = "<";
    described += std::to_string(s.size());
    described += " bytes, not a name or a number>";
    return described;
  }
  if (s.size() <= kMax) return std::string(s);
  std::size_t n = kMax;
  while (n > 0 && (static_cast<unsigned char>(s[n]) & 0xC0) == 0x80) --n;
  return std::string(s.substr(0, n)) + "...";
}

std::size_t line_of_offset(std::string_view text, std::size_t offset) {
  return 1 + static_cast<std::size_t>(std::count(text.begin(), text.begin() + offset, '\n'));
}

struct RawRow {
  std::size_t line;
  std::vector<std::string> fields;
};

// Splits one line (no line terminator) into trimmed, unquoted fields.
std::vector<std::string> split_fields(std::string_view line, std::string_view source,
                                      std::size_t line_no) {
  std::vector<std::string> fields;
  std::size_t i = 0;
  const std::size_t n = line.size();
  while (true) {
    while (i < n && is_blank(line[i])) ++i;
    std::string field;
    if (i < n && line[i] == '"') {
      // Quoted field: R's write.csv and Excel quote names; "" inside stands for one quote.
      ++i;
      bool closed = false;
      while (i < n) {
        if (line[i] == '"') {
          if (i + 1 < n && line[i + 1] == '"') {
            field.push_back('"');
            i += 2;
            continue;
          }
          ++i;
          closed = true;
          break;
        }
        field.push_back(line[i++]);
      }
      if (!closed) {
        fail_at(source, line_no,
                "unterminated quoted field (field " + std::to_string(fields.size() + 1) +
                    "; quoted fields may not span lines)");
      }
      while (i < n && is_blank(line[i])) ++i;
      if (i < n && line[i] != ',') {
        fail_at(source, line_no,
                "unexpected text after closing quote in field " + std::to_string(fields.size() + 1));
      }
    } else {
      const std::size_t start = i;
      while (i < n && line[i] != ',') {
        if (line[i] == '"') {
          fail_at(source, line_no,
                  "quote character inside unquoted field " + std::to_string(fields.size() + 1));
        }
        ++i;
      }
      field = std::string(trim(line.substr(start, i - start)));
    }
    fields.push_back(std::move(field));
    if (i >= n) break;
    ++i;  // the ','; a trailing ',' yields a final empty field, as in every CSV reader
  }
  return fields;
}

std::string join_names(std::span<const CsvColumn> spec) {
  std::string s;
  for (const auto& c : spec) {
    if (!s.empty()) s += ',';
    // Appends rather than "[" + name + "]": GCC 12 flags that temporary with a bogus -Wrestrict.
    if (!c.required) s += '[';
    s.append(c.name);
    if (!c.required) s += ']';
  }
  return s;
}

bool iequal(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           auto lower = [](char c) { return (c >= 'A' && c <= 'Z') ? char(c - 'A' + 'a') : c; };
           return lower(x) == lower(y);
         });
}

}  // namespace

void fail_at(std::string_view source, std::size_t line, std::string_view what) {
  std::string msg(source);
  msg += ':';
  msg += std::to_string(line);
  msg += ": ";
  msg += what;
  throw InputError(msg);
}

void fail_file(std::string_view source, std::string_view what) {
  std::string msg(source);
  msg += ": ";
  msg += what;
  throw InputError(msg);
}

void fail_write(std::string_view path) {
  const int e = errno;
  throw LibraryError(std::string(path) + ": write error (" + (e ? std::strerror(e) : "unknown reason") + ")");
}

std::string read_file_bytes(const std::filesystem::path& path) {
  std::error_code ec;
  const auto st = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(st)) fail_file(path.string(), "cannot open file (not found)");
  if (std::filesystem::is_directory(st)) fail_file(path.string(), "is a directory, not a file");
  // Refused before reading: a FIFO would block forever, a device (/dev/zero) never ends.
  if (!std::filesystem::is_regular_file(st))
    fail_file(path.string(), "is not a regular file (FIFO, device or socket); inputs must be regular files");
  const std::uintmax_t size = std::filesystem::file_size(path, ec);
  if (!ec && size > limits::kMaxInputBytes)
    fail_file(path.string(), std::to_string(size) + " bytes is above the input size limit of " +
                                 std::to_string(limits::kMaxInputBytes) + " bytes (docs/limits.md)");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail_file(path.string(), std::string("cannot open file (") + std::strerror(errno) + ")");
  std::ostringstream ss;
  ss << in.rdbuf();
  if (in.bad()) fail_file(path.string(), "read error");
  return std::move(ss).str();
}

std::optional<std::size_t> find_binary_byte(std::string_view text) {
  const auto* p = reinterpret_cast<const unsigned char*>(text.data());
  const std::size_t n = text.size();
  std::size_t i = 0;
  auto cont = [&](std::size_t k, unsigned lo = 0x80, unsigned hi = 0xBF) {
    return k < n && p[k] >= lo && p[k] <= hi;
  };
  while (i < n) {
    const unsigned c = p[i];
    if (c < 0x80) {
      if ((c < 0x20 && c != '\t' && c != '\n' && c != '\r') || c == 0x7F) return i;
      ++i;
      continue;
    }
    // RFC 3629 well-formed sequences only (no overlongs, surrogates or > U+10FFFF).
    std::size_t len = 0;
    if (c >= 0xC2 && c <= 0xDF) {
      len = cont(i + 1) ? 2 : 0;
    } else if (c == 0xE0) {
      len = cont(i + 1, 0xA0, 0xBF) && cont(i + 2) ? 3 : 0;
    } else if ((c >= 0xE1 && c <= 0xEC) || c == 0xEE || c == 0xEF) {
      len = cont(i + 1) && cont(i + 2) ? 3 : 0;
    } else if (c == 0xED) {
      len = cont(i + 1, 0x80, 0x9F) && cont(i + 2) ? 3 : 0;
    } else if (c == 0xF0) {
      len = cont(i + 1, 0x90, 0xBF) && cont(i + 2) && cont(i + 3) ? 4 : 0;
    } else if (c >= 0xF1 && c <= 0xF3) {
      len = cont(i + 1) && cont(i + 2) && cont(i + 3) ? 4 : 0;
    } else if (c == 0xF4) {
      len = cont(i + 1, 0x80, 0x8F) && cont(i + 2) && cont(i + 3) ? 4 : 0;
    }
    if (len == 0) return i;
    i += len;
  }
  return std::nullopt;
}


std::string csv_quote(std::string_view s) {
  const bool plain = s.find_first_of(",\"") == std::string_view::npos &&
                     (s.empty() || (!is_blank(s.front()) && !is_blank(s.back())));
  if (plain) return std::string(s);
  std::string q = "\"";
  for (char c : s) {
    if (c == '"') q += '"';
    q += c;
  }
  return q + '"';
}

std::string_view CsvTable::cell(std::size_t row, std::size_t col) const {
  if (row >= row_count() || col >= column_count()) {
    throw std::out_of_range("CsvTable::cell: row/column out of range");
  }
  return cells_[row * column_count() + col];
}

void CsvTable::fail(std::size_t row, std::string_view what) const {
  fail_at(source_, line(row), what);
}

void CsvTable::fail_file(std::string_view what) const { data::fail_file(source_, what); }

std::vector<std::optional<std::size_t>> CsvTable::match_columns(
    std::span<const CsvColumn> spec, std::vector<std::size_t>* extra) const {
  std::vector<std::optional<std::size_t>> idx(spec.size());
  std::vector<bool> used(header_.size(), false);
  for (std::size_t s = 0; s < spec.size(); ++s) {
    for (std::size_t c = 0; c < header_.size(); ++c) {
      if (header_[c] == spec[s].name) {
        idx[s] = c;
        used[c] = true;
      }
    }
  }
  std::string problems;
  auto add = [&](const std::string& p) {
    if (!problems.empty()) problems += ", ";
    problems += p;
  };
  for (std::size_t s = 0; s < spec.size(); ++s) {
    if (spec[s].required && !idx[s]) add("missing column " + std::string(spec[s].name));
  }
  for (std::size_t c = 0; c < header_.size(); ++c) {
    if (used[c]) continue;
    std::string p = "unexpected column '" + shown(header_[c]) + "'";
    bool typo = false;
    for (const auto& col : spec) {
      if (iequal(col.name, header_[c])) {
        p += " (did you mean " + std::string(col.name) + "? names are case-sensitive)";
        typo = true;
      }
    }
    if (extra && !typo) {
      extra->push_back(c);
      continue;
    }
    add(p);
  }
  if (!problems.empty()) {
    fail_at(source_, header_line_, problems + " (expected " + join_names(spec) + ")");
  }
  return idx;
}

double CsvTable::number(std::size_t row, std::size_t col) const {
  const std::string_view s = cell(row, col);
  const std::string& name = header_[col];
  if (s.empty()) fail(row, "empty cell in column " + name);
  const char* b = s.data();
  const char* e = s.data() + s.size();
  // from_chars rejects a leading '+', which spreadsheets sometimes write; accept exactly one.
  if (*b == '+' && b + 1 < e && b[1] != '-' && b[1] != '+') ++b;
  double v = 0.0;
  const auto r = std::from_chars(b, e, v, std::chars_format::general);
  if (r.ec == std::errc::result_out_of_range && r.ptr == e) {
    fail(row, name + "=" + shown(s) + " is outside the range of a finite double");
  }
  if (r.ec != std::errc() || r.ptr != e) fail(row, name + "='" + shown(s) + "' is not a number");
  // from_chars accepts "nan", "inf", "infinity": a value the models cannot use.
  if (!std::isfinite(v)) fail(row, name + "=" + shown(s) + " is not a finite number");
  return v;
}

double CsvTable::number_or_nan(std::size_t row, std::size_t col) const {
  if (cell(row, col).empty()) return std::numeric_limits<double>::quiet_NaN();
  return number(row, col);
}

double CsvTable::number_in(std::size_t row, std::size_t col, double lo, double hi,
                           std::string_view range_text) const {
  const double v = number(row, col);
  if (!(v >= lo && v <= hi)) {
    fail(row, header_[col] + "=" + shown(cell(row, col)) + " is outside " + std::string(range_text));
  }
  return v;
}

double CsvTable::number_in_or_nan(std::size_t row, std::size_t col, double lo, double hi,
                                  std::string_view range_text) const {
  if (cell(row, col).empty()) return std::numeric_limits<double>::quiet_NaN();
  return number_in(row, col, lo, hi, range_text);
}

std::vector<double> CsvTable::increasing_column(std::size_t col) const {
  std::vector<double> v(row_count());
  const std::string& name = header_[col];
  for (std::size_t r = 0; r < row_count(); ++r) {
    v[r] = number(r, col);
    if (r == 0) continue;
    if (v[r] == v[r - 1]) {
      fail(r, "duplicate " + name + "=" + shown(cell(r, col)) + " (also at line " +
                  std::to_string(line(r - 1)) + ")");
    }
    if (v[r] < v[r - 1]) {
      fail(r, name + "=" + shown(cell(r, col)) + " is before " + name + "=" +
                  shown(cell(r - 1, col)) + " at line " + std::to_string(line(r - 1)) +
                  ": times must be strictly increasing");
    }
  }
  return v;
}

CsvTable parse_csv(std::string_view text, std::string source) {
  // A UTF-8 BOM (Excel's "CSV UTF-8") is not part of the first column's name.
  if (text.size() >= 3 && text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);
  if (text.empty()) fail_file(source, "file is empty");
  if (const auto off = find_binary_byte(text)) {
    char byte[8];
    std::snprintf(byte, sizeof byte, "0x%02X", static_cast<unsigned char>(text[*off]));
    fail_at(source, line_of_offset(text, *off),
            "file looks binary (byte " + std::string(byte) + " at offset " + std::to_string(*off) +
                "; expected UTF-8 CSV text)");
  }

  std::vector<RawRow> raw;
  bool any_content = false;
  std::size_t line_no = 0;
  std::size_t pos = 0;
  while (pos < text.size()) {
    ++line_no;
    const std::size_t nl = text.find('\n', pos);
    std::string_view line = text.substr(pos, nl == std::string_view::npos ? text.npos : nl - pos);
    pos = (nl == std::string_view::npos) ? text.size() : nl + 1;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (line.find('\r') != std::string_view::npos) {
      fail_at(source, line_no, "carriage return inside a line (old Mac line endings?)");
    }
    const std::string_view t = trim(line);
    if (t.empty()) continue;
    any_content = true;
    if (t.front() == '#') continue;
    raw.push_back(RawRow{line_no, split_fields(line, source, line_no)});
  }
  if (!any_content) fail_file(source, "file is empty (only blank lines)");
  if (raw.empty()) fail_file(source, "no header row (file has only comment lines)");

  CsvTable t;
  t.source_ = std::move(source);
  t.header_line_ = raw.front().line;
  t.header_ = std::move(raw.front().fields);
  const std::size_t ncol = t.header_.size();
  for (std::size_t c = 0; c < ncol; ++c) {
    if (t.header_[c].empty()) {
      fail_at(t.source_, t.header_line_, "empty column name in header (column " + std::to_string(c + 1) + ")");
    }
    for (std::size_t d = 0; d < c; ++d) {
      if (t.header_[d] == t.header_[c]) {
        fail_at(t.source_, t.header_line_,
                "duplicate column '" + shown(t.header_[c]) + "' in header (columns " +
                    std::to_string(d + 1) + " and " + std::to_string(c + 1) + ")");
      }
    }
  }
  const std::size_t nrows = raw.size() - 1;
  t.cells_.reserve(nrows * ncol);
  t.lines_.reserve(nrows);
  for (std::size_t r = 1; r < raw.size(); ++r) {
    auto& row = raw[r];
    const std::size_t nf = row.fields.size();
    if (nf < ncol && r + 1 == raw.size()) {
      fail_at(t.source_, row.line,
              "truncated last line: " + std::to_string(nf) + " of " + std::to_string(ncol) +
                  " fields (file cut off?)");
    }
    if (nf != ncol) {
      fail_at(t.source_, row.line,
              std::to_string(nf) + " fields, header (line " + std::to_string(t.header_line_) +
                  ") has " + std::to_string(ncol));
    }
    for (auto& f : row.fields) t.cells_.push_back(std::move(f));
    t.lines_.push_back(row.line);
  }
  return t;
}

CsvTable read_csv(const std::filesystem::path& path) {
  return parse_csv(read_file_bytes(path), path.string());
}

}  // namespace cvsid::data
