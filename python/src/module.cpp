// cvsid._cvsid: the compiled part of the Python package cvsid (python/README.md). Errors of the
// C++ libraries become cvsid.InputError (a ValueError) and cvsid.LibraryError (a RuntimeError)
// with the same one-line message.
#include <charconv>
#include <mutex>
#include <optional>

#include "base/error.hpp"
#include "core/vocabulary.hpp"
#include "core/models/baroreflex.hpp"
#include "core/models/closed_loop.hpp"
#include "core/models/controller.hpp"
#include "core/models/open_loop.hpp"
#include "core/models/parameter_sets.hpp"
#include "fitting/fit.hpp"
#include "python/src/bindings.hpp"

namespace cvsid::py {

std::string shortest(double v) {
  char b[40];
  const auto r = std::to_chars(b, b + sizeof b, v);
  return std::string(b, r.ptr);
}

std::vector<std::string> assignments(const pb::dict& params) {
  std::vector<std::string> out;
  for (auto [k, v] : params) {
    const std::string name = pb::str(k);
    double x = 0;
    try {
      x = v.cast<double>();
    } catch (const pb::cast_error&) {
      throw InputError("params " + name + "=" + std::string(pb::str(v)) + ": value is not a number");
    }
    out.push_back(name + "=" + shortest(x));
  }
  return out;
}

namespace {
const char* rule_text(Rule r) {
  switch (r) {
    case Rule::Positive: return "> 0";
    case Rule::NonNegative: return ">= 0";
    case Rule::Fraction: return "within [0, 1]";
    case Rule::Any: return "any";
  }
  return "any";
}

std::span<const ParamInfo> table_of(const std::string& model) {
  if (const std::optional<ModelKind> k = from_string<ModelKind>(model)) {
    switch (*k) {
      case ModelKind::OpenLoop: return models::OpenLoop::params();
      case ModelKind::ClosedLoop: return models::ClosedLoop::params();
      case ModelKind::Controller: return models::Controller::params();
      case ModelKind::Baroreflex: return models::Baroreflex::params();
    }
  }
  throw InputError("model " + model + ": unknown model (known: open-loop, baroreflex, controller, closed-loop)");
}
}  // namespace

pb::dict param_table(std::span<const ParamInfo> table) {
  pb::list name, unit, rule, what;
  std::vector<double> value, lo, hi;
  for (const ParamInfo& p : table) {
    name.append(p.name), unit.append(p.unit), rule.append(rule_text(p.rule)), what.append(p.what);
    value.push_back(p.value);
    lo.push_back(p.value / fitting::kDefaultBoundFactor), hi.push_back(p.value * fitting::kDefaultBoundFactor);
  }
  pb::dict d;
  d["name"] = name, d["unit"] = unit, d["default"] = array(value), d["rule"] = rule;
  d["fit_lower"] = array(lo), d["fit_upper"] = array(hi), d["description"] = what;
  return d;
}

pb::array_t<double> array(const std::vector<double>& v, std::vector<pb::ssize_t> shape) {
  pb::array_t<double> a(shape);
  std::copy(v.begin(), v.end(), a.mutable_data());
  return a;
}
pb::array_t<double> array(const std::vector<double>& v) { return array(v, {static_cast<pb::ssize_t>(v.size())}); }

namespace {
extern "C" void on_sigint(int) { Interrupt::flag().store(true); }
}  // namespace

std::atomic<bool>& Interrupt::flag() {
  static std::atomic<bool> f{false};
  return f;
}

namespace {
// Calls may overlap (from Python threads): the first one in installs the handler, the last one
// out restores Python's.
std::mutex g_interrupt_mutex;
int g_interrupt_depth = 0;
struct sigaction g_interrupt_old = {};
}  // namespace

Interrupt::Interrupt() {
  const std::lock_guard<std::mutex> lock(g_interrupt_mutex);
  if (g_interrupt_depth++ > 0) return;
  flag().store(false);
  struct sigaction sa = {};
  sa.sa_handler = on_sigint;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, &g_interrupt_old);
}

Interrupt::~Interrupt() {
  const std::lock_guard<std::mutex> lock(g_interrupt_mutex);
  if (--g_interrupt_depth == 0) sigaction(SIGINT, &g_interrupt_old, nullptr);
}

void Interrupt::raise_if_requested(const std::string& what) const {
  if (!requested()) return;
  PyErr_SetString(PyExc_KeyboardInterrupt, what.c_str());
  throw pb::error_already_set();
}

}  // namespace cvsid::py

PYBIND11_MODULE(_cvsid, m) {
  namespace pb = pybind11;
  using namespace cvsid;
  m.doc() = "cvsid's C++ engine (python/README.md); use the package cvsid, which wraps these functions";
  m.attr("__version__") = CVSID_VERSION;
  pb::register_exception<InputError>(m, "InputError", PyExc_ValueError);
  pb::register_exception<LibraryError>(m, "LibraryError", PyExc_RuntimeError);
  m.def("param_table", [](const std::string& model) { return py::param_table(py::table_of(model)); }, pb::arg("model"),
        "The parameter table of a model: dict of columns name, unit, default, rule, fit_lower, fit_upper, description");
  m.def(
      "parameter_set",
      [](const std::string& model, const std::string& name) {
        const auto table = py::table_of(model);
        const std::vector<double> v = models::set_defaults(table, model, name, "parameter_set");
        pb::dict d;
        for (size_t i = 0; i < table.size(); ++i) d[pb::str(table[i].name)] = v[i];
        return d;
      },
      pb::arg("model"), pb::arg("name"),
      "Every parameter of a model with the named set applied (docs/model.md \"Parameter sets\"): dict name -> value");
  m.def("parameter_set_names", [](const std::string& model) { py::table_of(model); return models::parameter_set_names(model); },
        pb::arg("model"), "The parameter sets a model accepts, comma-separated (\"default,...\")");
  py::add_simulate(m);
  py::add_fit(m);
  py::add_population(m);
  py::add_study(m);
  py::add_wfdb(m);
}
