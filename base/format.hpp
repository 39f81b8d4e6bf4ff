// Numbers as text, in one place. Two formats, and one for durations:
//   shortest(v)     the shortest text that reads back as exactly v (std::to_chars): values
//                   written to files and resolved configurations, so rerunning reproduces them;
//   significant(v)  printf's %g with `digits` significant digits: values quoted in messages;
//   clock_time(s)   a duration in progress lines: "42s", "3m05s", "2h07m" ("?" if not finite).
// Header-only (data/ uses it without linking core).
#pragma once
#include <charconv>
#include <cmath>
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

inline std::string clock_time(double s) {
  if (!std::isfinite(s)) return "?";
  char b[32];
  const long t = std::lround(s);
  if (t >= 3600) std::snprintf(b, sizeof b, "%ldh%02ldm", t / 3600, t / 60 % 60);
  else if (t >= 60) std::snprintf(b, sizeof b, "%ldm%02lds", t / 60, t % 60);
  else std::snprintf(b, sizeof b, "%lds", t);
  return b;
}

}  // namespace cvsid
