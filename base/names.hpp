// Enum name tables: an enum E gets one table, Names<E>::all (every value with its name, in the
// order help texts list them), specialised beside E; to_string, from_string, names_list and
// parse follow from it. Strings are parsed into enums once, at the edge (cli/, the config
// readers, python/src/); below that, code switches on the enum. core/vocabulary.hpp holds the
// engine's enums, data/ and studies/ their own beside their types.
#pragma once
#include <array>
#include <initializer_list>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

#include "base/error.hpp"

namespace cvsid {

template <class E>
struct Names;  // Names<E>::all: every value of E with its name, in the order help texts list them

template <class E>
concept Named = requires { Names<E>::all; };

template <Named E>
constexpr std::string_view to_string(E e) {
  for (const auto& [v, n] : Names<E>::all)
    if (v == e) return n;
  return "?";  // unreachable for a value of E's table
}

// The value named s, if it is one of `allowed` (empty: any value of E).
template <Named E>
constexpr std::optional<E> from_string(std::string_view s, std::initializer_list<E> allowed = {}) {
  for (const auto& [v, n] : Names<E>::all)
    if (n == s) {
      if (allowed.size() == 0) return v;
      for (E a : allowed)
        if (a == v) return v;
    }
  return std::nullopt;
}

// "cvodes, batch" — the names of `allowed` (empty: all of E) for messages and help.
template <Named E>
std::string names_list(std::initializer_list<E> allowed = {}, std::string_view sep = ", ") {
  std::string s;
  for (const auto& [v, n] : Names<E>::all) {
    bool ok = allowed.size() == 0;
    for (E a : allowed) ok = ok || a == v;
    if (ok) s += (s.empty() ? "" : std::string(sep)) + std::string(n);
  }
  return s;
}

// The value named s; InputError "<field>: "<s>" must be one of <names>" otherwise.
template <Named E>
E parse(std::string_view s, const std::string& field, std::initializer_list<E> allowed = {}) {
  if (auto v = from_string<E>(s, allowed)) return *v;
  throw InputError(field + ": \"" + std::string(s) + "\" must be one of " + names_list<E>(allowed));
}

}  // namespace cvsid
