// The TOML config reader shared by `cvsid study` (study_config.cpp), `cvsid tune` (tune_config.cpp)
// and `cvsid fit --config` (cli/fit_config.cpp): typed look-ups on toml++ nodes whose every
// failure is an InputError "<file>[:<line>]: <dotted key>: <rule>". Header-only, not installed.
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <initializer_list>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <toml++/toml.h>
#include <vector>

#include "base/error.hpp"
#include "base/format.hpp"
#include "base/names.hpp"

namespace cvsid::studies {

// "\"text\"" with TOML escapes for '"' and '\\'.
inline std::string toml_quoted(const std::string& s) {
  std::string q = "\"";
  for (char ch : s) q += (ch == '"' || ch == '\\') ? std::string("\\") + ch : std::string(1, ch);
  return q + "\"";
}

struct TomlReader {
  std::string source;  // the config file's name, first part of every message

  static std::string list(std::initializer_list<std::string_view> names) {
    std::string s;
    for (auto n : names) s += (s.empty() ? "" : ", ") + std::string(n);
    return s;
  }
  [[noreturn]] void fail(const toml::node* n, const std::string& key, const std::string& rule) const {
    std::string where = source;
    if (n && n->source().begin.line > 0) where += ":" + std::to_string(n->source().begin.line);
    throw InputError(where + ": " + key + ": " + rule);
  }
  // Rejects keys of t not in `known` ("<prefix><key>: unknown key (known: ...)").
  void only(const toml::table& t, const std::string& prefix, std::initializer_list<std::string_view> known) const {
    for (auto&& [k, v] : t)
      if (std::find(known.begin(), known.end(), k.str()) == known.end())
        fail(&v, prefix + std::string(k.str()), "unknown key (known: " + list(known) + ")");
  }
  // The key of t that holds setting `k`: `old` (its deprecated spelling) when only that is given,
  // with a one-line deprecation message on stderr; both given is an error.
  std::string_view renamed(const toml::table& t, std::string_view k, std::string_view old, const std::string& prefix) const {
    const toml::node* n = t.get(old);
    if (!n) return k;
    const std::string was = prefix + std::string(old), now = prefix + std::string(k);
    if (t.get(k)) fail(n, was, "give " + now + " only (" + was + " is its deprecated name)");
    std::string where = source;
    if (n->source().begin.line > 0) where += ":" + std::to_string(n->source().begin.line);
    std::fprintf(stderr, "cvsid: warning: %s: %s is deprecated, write %s\n", where.c_str(), was.c_str(), now.c_str());
    return old;
  }
  const toml::table* table(const toml::table& t, std::string_view k, const std::string& key) const {
    const toml::node* n = t.get(k);
    if (!n) return nullptr;
    if (!n->is_table()) fail(n, key, "must be a table");
    return n->as_table();
  }
  double number(const toml::node& n, const std::string& key) const {
    if (!n.is_number()) fail(&n, key, "must be a number");
    const double v = *n.value<double>();
    if (!std::isfinite(v)) fail(&n, key, "must be finite");
    return v;
  }
  // Optional number `k` of t, kept in `out` when absent; `ok` is the rule, `rule` its text.
  template <class Ok>
  void number(const toml::table& t, std::string_view k, const std::string& key, double& out, Ok ok,
              const std::string& rule) const {
    const toml::node* n = t.get(k);
    if (!n) return;
    const double v = number(*n, key);
    if (!ok(v)) fail(n, key, significant(v) + " " + rule);
    out = v;
  }
  long integer(const toml::table& t, std::string_view k, const std::string& key, long def, long lo, long hi) const {
    const toml::node* n = t.get(k);
    if (!n) return def;
    if (!n->is_integer()) fail(n, key, "must be an integer");
    const long v = static_cast<long>(*n->value<int64_t>());
    if (v < lo || v > hi) fail(n, key, std::to_string(v) + " must be within " + std::to_string(lo) + ".." + std::to_string(hi));
    return v;
  }
  std::string string(const toml::node& n, const std::string& key) const {
    if (!n.is_string()) fail(&n, key, "must be a string");
    return *n.value<std::string>();
  }
  // Optional string `k` of t (def when absent), one of `allowed` unless that is empty.
  std::string string(const toml::table& t, std::string_view k, const std::string& key, const std::string& def,
                     std::initializer_list<std::string_view> allowed = {}) const {
    const toml::node* n = t.get(k);
    if (!n) return def;
    std::string v = string(*n, key);
    if (allowed.size() && std::find(allowed.begin(), allowed.end(), v) == allowed.end())
      fail(n, key, "\"" + v + "\" must be one of " + list(allowed));
    return v;
  }
  // Optional string `k` of t naming a value of E (core/vocabulary.hpp), one of `allowed` unless
  // that is empty; def when absent.
  template <Named E>
  E choice(const toml::table& t, std::string_view k, const std::string& key, E def, std::initializer_list<E> allowed = {}) const {
    return optional_choice<E>(t, k, key, allowed).value_or(def);
  }
  // As choice, nullopt when absent (a required key the caller reports with its own hint).
  template <Named E>
  std::optional<E> optional_choice(const toml::table& t, std::string_view k, const std::string& key,
                                   std::initializer_list<E> allowed = {}) const {
    const toml::node* n = t.get(k);
    if (!n) return std::nullopt;
    const std::string v = string(*n, key);
    const std::optional<E> e = from_string<E>(v, allowed);
    if (!e) fail(n, key, "\"" + v + "\" must be one of " + names_list<E>(allowed));
    return e;
  }
  // A number or an array of numbers.
  std::vector<double> numbers(const toml::node& n, const std::string& key) const {
    std::vector<double> v;
    if (const toml::array* a = n.as_array()) {
      for (const toml::node& e : *a) v.push_back(number(e, key));
    } else {
      v.push_back(number(n, key));
    }
    return v;
  }
  // Runs f(); an InputError it throws becomes "<where>: <key>: <what>".
  template <class F>
  void checked(const toml::node* n, const std::string& key, F&& f) const {
    try {
      f();
    } catch (const InputError& e) {
      fail(n, key, e.what());
    }
  }

  // A table whose keys are looked up by their short name: messages name "<prefix><key>", so a
  // key is spelled once at each call.
  struct Section {
    const TomlReader& rd;
    const toml::table& t;
    std::string prefix;  // "solver." ("" for the root)
    std::string key(std::string_view k) const { return prefix + std::string(k); }
    void only(std::initializer_list<std::string_view> known) const { rd.only(t, prefix, known); }
    template <class Ok>
    void number(std::string_view k, double& out, Ok ok, const std::string& rule) const {
      rd.number(t, k, key(k), out, ok, rule);
    }
    long integer(std::string_view k, long def, long lo, long hi) const { return rd.integer(t, k, key(k), def, lo, hi); }
    template <Named E>
    E choice(std::string_view k, E def, std::initializer_list<E> allowed = {}) const {
      return rd.choice(t, k, key(k), def, allowed);
    }
    // The key holding setting k: its deprecated spelling `old` when only that is given (renamed()).
    std::string_view renamed(std::string_view k, std::string_view old) const { return rd.renamed(t, k, old, prefix); }
  };
  // t as a Section: name is the table's dotted name ("solver"; "" for the root).
  Section section(const toml::table& t, const std::string& name) const { return {*this, t, name.empty() ? "" : name + "."}; }
};

}  // namespace cvsid::studies
