// The formula compiler and evaluator (base/formula.hpp): recursive descent to postfix code.
#include "base/formula.hpp"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>

#include "base/error.hpp"
#include "base/limits.hpp"

namespace cvsid {

namespace {

enum Code { Const, Var, Neg, Not, Add, Sub, Mul, Div, Pow, Lt, Le, Gt, Ge, Eq, Ne, And, Or, Cond, Exp, Log, Sqrt, Abs, Min, Max };

struct Fn {
  const char* name;
  int code, args;
};
constexpr Fn kFunctions[] = {{"exp", Exp, 1},  {"log", Log, 1}, {"sqrt", Sqrt, 1}, {"abs", Abs, 1},
                             {"min", Min, 2},  {"max", Max, 2}, {"pow", Pow, 2}};

// Recursive descent straight to postfix code; one function per precedence level.
class Parser {
 public:
  Parser(const std::string& s, std::span<const std::string> vars, const std::string& ctx)
      : s_(s), vars_(vars), ctx_(ctx) {}

  std::vector<Formula::Op> run() {
    ternary();
    skip();
    if (i_ < s_.size()) fail("unexpected '" + std::string(1, s_[i_]) + "'");
    return std::move(code_);
  }

 private:
  [[noreturn]] void fail(const std::string& why) const {
    const std::string shown = s_.size() > 80 ? s_.substr(0, 77) + "..." : s_;  // one readable line
    throw InputError(ctx_ + ": \"" + shown + "\" at character " + std::to_string(i_ + 1) + ": " + why);
  }
  void skip() {
    while (i_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[i_]))) ++i_;
  }
  bool eat(const char* tok) {
    skip();
    const std::size_t n = std::char_traits<char>::length(tok);
    if (s_.compare(i_, n, tok) != 0) return false;
    // "<" must not swallow the "<" of "<=", "=" alone is not an operator.
    if (n == 1 && i_ + 1 < s_.size() && (tok[0] == '<' || tok[0] == '>' || tok[0] == '!') && s_[i_ + 1] == '=') return false;
    i_ += n;
    return true;
  }
  void emit(int c, double v = 0) { code_.push_back({c, v}); }
  // Every recursion passes ternary() or nested_unary(): one level each, bounded so that a deeply
  // nested formula is an error instead of a stack overflow.
  struct Level {
    Parser& p;
    explicit Level(Parser& q) : p(q) {
      if (++p.depth_ > limits::kMaxFormulaDepth)
        p.fail("nested deeper than " + std::to_string(limits::kMaxFormulaDepth) +
               " levels (parentheses, function calls, ?:, prefix operators; docs/limits.md)");
    }
    ~Level() { --p.depth_; }
  };

  void ternary() {
    const Level level(*this);
    logic_or();
    if (eat("?")) {
      ternary();
      if (!eat(":")) fail("expected ':' of '?:'");
      ternary();
      emit(Cond);
    }
  }
  void logic_or() {
    logic_and();
    while (eat("||")) logic_and(), emit(Or);
  }
  void logic_and() {
    equality();
    while (eat("&&")) equality(), emit(And);
  }
  void equality() {
    relation();
    for (;;) {
      if (eat("==")) relation(), emit(Eq);
      else if (eat("!=")) relation(), emit(Ne);
      else return;
    }
  }
  void relation() {
    additive();
    for (;;) {
      if (eat("<=")) additive(), emit(Le);
      else if (eat(">=")) additive(), emit(Ge);
      else if (eat("<")) additive(), emit(Lt);
      else if (eat(">")) additive(), emit(Gt);
      else return;
    }
  }
  void additive() {
    term();
    for (;;) {
      if (eat("+")) term(), emit(Add);
      else if (eat("-")) term(), emit(Sub);
      else return;
    }
  }
  void term() {
    unary();
    for (;;) {
      if (eat("*")) unary(), emit(Mul);
      else if (eat("/")) unary(), emit(Div);
      else return;
    }
  }
  void unary() {
    if (eat("-")) return nested_unary(), emit(Neg);
    if (eat("+")) return nested_unary();
    if (eat("!")) return nested_unary(), emit(Not);
    power();
  }
  void nested_unary() {
    const Level level(*this);
    unary();
  }
  void power() {
    primary();
    if (eat("^")) nested_unary(), emit(Pow);  // right-assoc: 2^-1 and 2^3^2 = 2^(3^2)
  }
  void primary() {
    skip();
    if (i_ >= s_.size()) fail("expected a number, a name or '('");
    const char c = s_[i_];
    if (eat("(")) {
      ternary();
      if (!eat(")")) fail("expected ')'");
      return;
    }
    if (std::isdigit(static_cast<unsigned char>(c)) || c == '.') {
      char* end = nullptr;
      const double v = std::strtod(s_.c_str() + i_, &end);
      if (end == s_.c_str() + i_) fail("malformed number");
      i_ = static_cast<std::size_t>(end - s_.c_str());
      return emit(Const, v);
    }
    if (!(std::isalpha(static_cast<unsigned char>(c)) || c == '_')) fail("expected a number, a name or '('");
    const std::size_t start = i_;
    while (i_ < s_.size() && (std::isalnum(static_cast<unsigned char>(s_[i_])) || s_[i_] == '_')) ++i_;
    const std::string name = s_.substr(start, i_ - start);
    if (eat("(")) {
      for (const Fn& f : kFunctions)
        if (name == f.name) {
          for (int a = 0; a < f.args; ++a) {
            if (a > 0 && !eat(",")) fail(name + "() takes " + std::to_string(f.args) + " arguments");
            ternary();
          }
          if (!eat(")")) fail(name + "() takes " + std::to_string(f.args) + " argument" + (f.args > 1 ? "s" : "") + ": expected ')'");
          return emit(f.code);
        }
      i_ = start;
      fail("unknown function '" + name + "' (known: exp, log, sqrt, abs, min, max, pow)");
    }
    for (std::size_t v = 0; v < vars_.size(); ++v)
      if (vars_[v] == name) return emit(Var, static_cast<double>(v));
    std::string known;
    for (const auto& v : vars_) known += (known.empty() ? "" : ", ") + v;
    i_ = start;
    fail("unknown name '" + name + "' (known: " + known + ")");
  }

  const std::string& s_;
  std::span<const std::string> vars_;
  const std::string& ctx_;
  std::size_t i_ = 0;
  int depth_ = 0;
  std::vector<Formula::Op> code_;
};

}  // namespace

Formula::Formula(std::string text, std::span<const std::string> vars, const std::string& context)
    : text_(std::move(text)) {
  code_ = Parser(text_, vars, context).run();
  int d = 0;
  for (const Op& op : code_) {
    d += (op.code == Const || op.code == Var) ? 1 : (op.code == Cond ? -2 : (op.code <= Not || (op.code >= Exp && op.code <= Abs)) ? 0 : -1);
    depth_ = std::max(depth_, d);
  }
}

bool Formula::uses(std::size_t var) const {
  return std::any_of(code_.begin(), code_.end(),
                     [&](const Op& op) { return op.code == Var && static_cast<std::size_t>(op.value) == var; });
}

double Formula::eval(std::span<const double> vars) const {
  double st[64] = {};
  std::vector<double> big;  // formulas deeper than 64 are unusual: use the heap for them
  double* s = st;
  if (depth_ > 64) big.resize(static_cast<std::size_t>(depth_)), s = big.data();
  int n = 0;
  for (const Op& op : code_) {
    switch (op.code) {
      case Const: s[n++] = op.value; break;
      case Var: s[n++] = vars[static_cast<std::size_t>(op.value)]; break;
      case Neg: s[n - 1] = -s[n - 1]; break;
      case Not: s[n - 1] = s[n - 1] == 0 ? 1 : 0; break;
      case Exp: s[n - 1] = std::exp(s[n - 1]); break;
      case Log: s[n - 1] = std::log(s[n - 1]); break;
      case Sqrt: s[n - 1] = std::sqrt(s[n - 1]); break;
      case Abs: s[n - 1] = std::abs(s[n - 1]); break;
      case Cond: n -= 2; s[n - 1] = s[n - 1] != 0 ? s[n] : s[n + 1]; break;
      default: {
        const double b = s[--n], a = s[n - 1];
        double& r = s[n - 1];
        switch (op.code) {
          case Add: r = a + b; break;
          case Sub: r = a - b; break;
          case Mul: r = a * b; break;
          case Div: r = a / b; break;
          case Pow: r = std::pow(a, b); break;
          case Lt: r = a < b; break;
          case Le: r = a <= b; break;
          case Gt: r = a > b; break;
          case Ge: r = a >= b; break;
          case Eq: r = a == b; break;
          case Ne: r = a != b; break;
          case And: r = (a != 0) && (b != 0); break;
          case Or: r = (a != 0) || (b != 0); break;
          case Min: r = std::fmin(a, b); break;
          case Max: r = std::fmax(a, b); break;
        }
      }
    }
  }
  return s[0];
}

}  // namespace cvsid
