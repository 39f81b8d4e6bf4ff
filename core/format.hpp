// Numbers as text, in one place. Two formats:
//   shortest(v)     the shortest text that reads back as exactly v (std::to_chars): values
//                   written to files and resolved configurations, so rerunning reproduces them;
//   significant(v)  printf's %g with `digits` significant digits: values quoted in messages.
// Header-only (data/ uses it without linking core).
#pragma once
#include <charconv>
#include <cstdio>
#include <string>

namespace cvsid {

inline std::string shortest(double v) {
  char b[40];
  return std::string(b, std::to_chars(b, b + sizeof b, v).ptr);
}

// shortest(v), with ".0" added where it would read as an integer (TOML floats stay floats).
inline std::string shortest_float(double v) {
  std::string s = shortest(v);
  if (s.find_first_of(".eni") == std::string::npos) s += ".0";
  return s;
}

inline std::string significant(double v, int digits = 6) {
  char b[48];
  std::snprintf(b, sizeof b, "%.*g", digits, v);
  return b;
}

}  // namespace cvsid
