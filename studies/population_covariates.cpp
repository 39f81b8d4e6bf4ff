#include "studies/population_covariates.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <limits>

#include "base/error.hpp"
#include "base/format.hpp"

namespace cvsid::studies {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// docs/model.md's covariate model is centred at age 40.
constexpr double kAgeRef = 40;

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t"), e = s.find_last_not_of(" \t");
  return b == std::string::npos ? "" : s.substr(b, e - b + 1);
}

bool is_identifier(const std::string& s) {
  if (s.empty() || !(std::isalpha(static_cast<unsigned char>(s[0])) || s[0] == '_')) return false;
  return std::all_of(s.begin(), s.end(), [](char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '_'; });
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// The formula variables: age, sex_female, then the manifest's extra columns that can be named.
// A column sex_female matters only when there are covariates (a fit without them ignores it).
std::vector<std::string> variables_of(const data::Cohort& c, bool any_term) {
  std::vector<std::string> v{"age", "sex_female"};
  for (const auto& n : c.extra_columns) {
    if (n == "sex_female" && !any_term) continue;
    if (n == "sex_female") {
      throw InputError(c.source + ": column sex_female: an extra column may not be named like the built-in covariate "
                                  "sex_female (1 for women, from the sex column)");
    }
    if (is_identifier(n)) v.push_back(n);
  }
  return v;
}

}  // namespace

std::vector<std::string> split_top_level(const std::string& s, char sep) {
  std::vector<std::string> out;
  std::string cur;
  int depth = 0;
  for (char c : s) {
    depth += c == '(' ? 1 : c == ')' ? -1 : 0;
    if (c == sep && depth == 0) {
      if (!trim(cur).empty()) out.push_back(trim(cur));
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (!trim(cur).empty()) out.push_back(trim(cur));
  return out;
}

std::vector<CovariateRelation> covariate_relations(const std::string& text, const std::string& flag) {
  std::vector<CovariateRelation> out;
  for (const auto& rule : split_top_level(text, ';')) {
    const auto colon = rule.find(':');
    const std::string param = colon == std::string::npos ? "" : trim(rule.substr(0, colon));
    const auto terms = colon == std::string::npos ? std::vector<std::string>{} : split_top_level(rule.substr(colon + 1), ',');
    if (param.empty() || terms.empty())
      throw InputError(flag + " " + text + ": \"" + rule + "\": expected PARAM: term, term (e.g. K2: age, sex)");
    for (const auto& t : terms) {
      CovariateRelation r{param, t};
      if (std::find(out.begin(), out.end(), r) != out.end())
        throw InputError(flag + " " + text + ": " + r.label() + " is listed twice");
      out.push_back(std::move(r));
    }
  }
  return out;
}

std::string covariate_text(const std::vector<CovariateRelation>& relations) {
  std::vector<std::pair<std::string, std::string>> rules;  // (param, "term, term")
  for (const auto& r : relations) {
    auto it = std::find_if(rules.begin(), rules.end(), [&](const auto& x) { return x.first == r.param; });
    if (it == rules.end()) rules.emplace_back(r.param, r.term);
    else it->second += ", " + r.term;
  }
  std::string out;
  for (const auto& [param, terms] : rules) out += (out.empty() ? "" : "; ") + param + ": " + terms;
  return out;
}

PopulationCovariates::PopulationCovariates(const std::string& text, const std::vector<std::string>& random,
                                           const std::string& random_flag, const data::Cohort& cohort,
                                           const std::string& flag)
    : terms_(random.size()) {
  const std::vector<std::string> rules = split_top_level(text, ';');
  const std::vector<std::string> names = variables_of(cohort, !rules.empty());
  const std::size_t N = cohort.patients.size();
  // Values of every variable a term uses, read once per column (NaN = empty cell).
  std::vector<std::vector<double>> column(names.size());
  for (std::size_t i = 0; i < N; ++i) {
    column[0].push_back(cohort.patients[i].age);
    column[1].push_back(cohort.patients[i].sex == 'F' ? 1.0 : 0.0);
  }
  auto read_column = [&](std::size_t v, const std::string& param) {
    if (column[v].empty()) column[v] = data::numeric_column(cohort, names[v], "a covariate of " + flag + " " + param + " must be numeric");
  };
  for (const auto& rule : rules) {
    const auto colon = rule.find(':');
    if (colon == std::string::npos)
      throw InputError(flag + " " + text + ": \"" + rule + "\": expected PARAM: term, term (e.g. K2: age, sex)");
    const std::string param = trim(rule.substr(0, colon));
    const auto it = std::find(random.begin(), random.end(), param);
    if (it == random.end())
      throw InputError(flag + " " + text + ": " + param + " is not a random-effect parameter (--random " + random_flag + ")");
    auto& list = terms_[static_cast<std::size_t>(it - random.begin())];
    const std::string ctx = flag + " " + param;
    for (const auto& t : split_top_level(rule.substr(colon + 1), ',')) {
      std::string f = t;
      if (t == "age") {
        f = "age - " + shortest(kAgeRef);
      } else if (t == "sex") {
        f = "sex_female";
      } else if (is_identifier(t)) {
        const auto v = std::find(names.begin(), names.end(), t);
        if (v == names.end()) {
          try {
            data::numeric_column(cohort, t, "");  // throws: not in the manifest
          } catch (const InputError& e) {
            throw InputError(ctx + ": \"" + t + "\": " + e.what());
          }
        }
        const auto k = static_cast<std::size_t>(v - names.begin());
        read_column(k, param);
        std::vector<double> present;
        for (double x : column[k])
          if (!std::isnan(x)) present.push_back(x);
        const bool indicator = std::all_of(present.begin(), present.end(), [](double x) { return x == 0 || x == 1; });
        if (!present.empty() && !indicator) f = t + " - " + shortest(median(present));
      }
      Formula formula(f, names, ctx);
      for (std::size_t v = 2; v < names.size(); ++v)
        if (formula.uses(v)) read_column(v, param);
      list.push_back({t, std::move(formula)});
    }
  }
  // Per patient: the variables' values, and the first empty cell of a used column.
  vars_.assign(N, std::vector<double>(names.size(), 0.0));
  missing_.assign(N, "");
  for (std::size_t i = 0; i < N; ++i)
    for (std::size_t v = 0; v < names.size(); ++v) {
      if (column[v].empty()) continue;  // not used by any term
      vars_[i][v] = column[v][i];
      if (std::isnan(column[v][i]) && missing_[i].empty())
        missing_[i] = "covariate " + names[v] + ": empty cell at " + cohort.source + ":" + std::to_string(cohort.patients[i].line);
    }
  // A term with one value in every patient that has one cannot be told from the intercept.
  for (std::size_t j = 0; j < terms_.size(); ++j)
    for (std::size_t k = 0; k < terms_[j].size(); ++k) {
      double lo = std::numeric_limits<double>::infinity(), hi = -lo;
      std::size_t n = 0;
      for (std::size_t i = 0; i < N; ++i) {
        if (!missing_[i].empty()) continue;
        const double x = value(i, j, k);
        lo = std::min(lo, x), hi = std::max(hi, x), ++n;
      }
      if (n == 0 || !(hi > lo))
        throw InputError(flag + " " + random[j] + ": term " + terms_[j][k].label + " (" + terms_[j][k].formula.text() +
                         ") is constant" + (n ? " (" + shortest(lo) + " in all " + std::to_string(n) + " patients with a value" : " (no patient has a value") +
                         " in " + cohort.source + "): its coefficient cannot be estimated");
    }
}

void PopulationCovariates::exclude_missing_of(const PopulationCovariates& wider) {
  if (wider.missing_.size() != missing_.size()) throw LibraryError("exclude_missing_of: covariates of another cohort");
  for (std::size_t i = 0; i < missing_.size(); ++i)
    if (missing_[i].empty()) missing_[i] = wider.missing_[i];
}

std::size_t PopulationCovariates::n_coefficients() const {
  std::size_t b = 0;
  for (const auto& t : terms_) b += 1 + t.size();
  return b;
}

double PopulationCovariates::value(std::size_t i, std::size_t j, std::size_t k) const {
  if (!missing_.at(i).empty()) return kNaN;
  return terms_.at(j).at(k).formula.eval(vars_.at(i));
}

std::vector<double> PopulationCovariates::design(std::size_t i) const {
  const std::size_t R = terms_.size(), B = n_coefficients();
  std::vector<double> X(R * B, 0.0);
  std::size_t col = 0;
  for (std::size_t j = 0; j < R; ++j) {
    X[j * B + col++] = 1.0;
    for (std::size_t k = 0; k < terms_[j].size(); ++k, ++col)
      if (missing_.at(i).empty()) X[j * B + col] = value(i, j, k);
  }
  return X;
}

}  // namespace cvsid::studies
