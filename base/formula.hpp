// Formula: an arithmetic expression over named variables, compiled once and evaluated many
// times: the covariate models of studies (studies/covariates.hpp) and the covariate terms of
// population fits (studies/population_covariates.hpp).
// Grammar (C-like precedence, lowest first):  c ? a : b  (right-assoc) | || | && | == != |
// < <= > >= | + - | * / | unary - + ! | ^ (power, right-assoc, binds tighter than unary minus) |
// number, name, name(args), (expr). Functions: exp log sqrt abs (1 argument), min max pow (2).
// Comparisons and logic give 1 or 0; a value is true when != 0. Both branches of ?: are
// evaluated (a formula is pure, so this only matters for the cost). Nesting is bounded by
// base/limits.hpp kMaxFormulaDepth.
// Thread-safety: a compiled Formula is immutable; eval is pure.
#pragma once
#include <cstddef>
#include <span>
#include <string>
#include <vector>

namespace cvsid {

class Formula {
 public:
  // Compiles `text` over the variables `vars` (eval takes their values in the same order).
  // InputError "<context>: \"<text>\" at character k: <rule>" on a syntax error, an unknown
  // name (the message lists the known ones) or a wrong number of function arguments.
  Formula(std::string text, std::span<const std::string> vars, const std::string& context);
  double eval(std::span<const double> vars) const;
  const std::string& text() const { return text_; }
  // Whether the formula reads variable `var` (an index into the constructor's `vars`).
  bool uses(std::size_t var) const;

  struct Op {
    int code;      // operation (see covariates.cpp)
    double value;  // constant, or variable index
  };

 private:
  std::string text_;
  std::vector<Op> code_;  // postfix program
  int depth_ = 0;         // stack depth it needs
};

}  // namespace cvsid
