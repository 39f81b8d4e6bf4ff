// cvsid.study: a parameter study (studies/study.hpp) in one process, the rows `cvsid study`
// computes for the same configuration (cli/cmd_study.cpp: the same design, batches, outputs and
// analysis; no MPI, no --resume). With out=, the file is written as OUT.part, batch by batch,
// and renamed onto OUT at the end, as the executable writes it.
#include <cmath>
#include <filesystem>
#include <optional>

#include "base/error.hpp"
#include "python/src/bindings.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"
#include "results/study_io.hpp"
#include "studies/study.hpp"
#include "studies/study_table.hpp"  // the plain /study tables, as the executable writes them

namespace cvsid::py {

namespace {

pb::array_t<double> matrix(const std::vector<double>& v, size_t cols) {
  const auto c = static_cast<pb::ssize_t>(cols);
  return array(v, {c == 0 ? 0 : static_cast<pb::ssize_t>(v.size()) / c, c});
}

pb::dict study_py(const std::string& config, const std::string& text, const std::string& out, bool force, int threads,
                  long batch, const std::string& command) {
  if (config.empty() == text.empty()) throw InputError("study: give exactly one of config (a file) or text (its TOML)");
  if (threads < 1) throw InputError("threads=" + std::to_string(threads) + ": must be >= 1");
  if (batch < 0) throw InputError("batch=" + std::to_string(batch) + ": must be >= 1 (0: the default)");
  const studies::StudyConfig cfg = config.empty()
                                       ? studies::parse_study_config(text, "text", std::filesystem::current_path())
                                       : studies::read_study_config(config);
  const studies::Design design = studies::make_design(cfg.design, cfg.factors, cfg.source + ": design");
  const results::StudyLayout l = studies::layout_of(cfg, design);
  const size_t M = design.M, Q = l.output_names.size(), P = l.param_names.size();
  std::optional<results::Output> output;
  std::optional<results::File> file;
  if (!out.empty()) {
    std::vector<std::string> inputs{config};  // the config and every file it names
    inputs.insert(inputs.end(), cfg.files.begin(), cfg.files.end());
    output.emplace(results::OutputSpec{out, std::string(results::schema::kStudy), inputs, force,
                                       results::OutputSpec::Kind::Incremental});
    file.emplace(output->create({CVSID_VERSION, command, cfg.resolved, {}}));
    results::create_study(*file, l);
  }
  std::vector<double> outputs(M * Q, NAN);
  std::vector<RowStatus> status(M, RowStatus::NotRun);
  const size_t B = batch > 0 ? static_cast<size_t>(batch) : studies::default_batch_size(cfg, threads, M);
  std::vector<size_t> all(M), rows;
  for (size_t i = 0; i < M; ++i) all[i] = i;
  Interrupt stop;
  for (size_t b = 0, e = 0; b < M; b = e) {
    e = studies::batch_end(cfg, all, b, B);
    rows.assign(all.begin() + static_cast<std::ptrdiff_t>(b), all.begin() + static_cast<std::ptrdiff_t>(e));
    {
      pb::gil_scoped_release nogil;
      studies::evaluate_samples(cfg, design, rows, threads, std::span<double>(outputs).subspan(b * Q, rows.size() * Q),
                                std::span<RowStatus>(status).subspan(b, rows.size()));
      if (file)
        results::write_study_rows(*file, rows, std::span<const double>(outputs).subspan(b * Q, rows.size() * Q),
                                  std::span<const RowStatus>(status).subspan(b, rows.size()), Q);
    }
    if (Interrupt::requested()) {
      if (file) file->close();
      stop.raise_if_requested("cvsid.study interrupted: " + std::to_string(b + rows.size()) + " of " + std::to_string(M) +
                              " samples computed" + (file ? " and committed in " + output->temp() : std::string()));
    }
  }
  const studies::Analysis an = studies::analyze(cfg, design, outputs);
  if (file) {
    results::write_study_analysis(*file, studies::analysis_table(studies::Analysis(an)), P, Q);
    output->commit(*file);
  }
  pb::dict d;
  d["model"] = std::string(to_string(cfg.model)), d["design"] = l.design, d["protocol"] = cfg.protocol, d["config"] = cfg.resolved;
  d["param_names"] = l.param_names, d["output_names"] = l.output_names;
  d["samples"] = matrix(design.values, P), d["outputs"] = matrix(outputs, Q);
  std::vector<std::int64_t> codes;
  for (RowStatus st : status) codes.push_back(static_cast<std::int64_t>(st));  // the /study/status codes
  d["status"] = codes;
  if (an.sobol) {
    pb::dict s;
    s["S1"] = matrix(an.sobol->S1, Q), s["ST"] = matrix(an.sobol->ST, Q);
    s["S1_conf"] = matrix(an.sobol->S1_conf, Q), s["ST_conf"] = matrix(an.sobol->ST_conf, Q);
    d["sobol"] = s;
  }
  if (an.morris) {
    pb::dict s;
    s["mu_star"] = matrix(an.morris->mu_star, Q), s["mu"] = matrix(an.morris->mu, Q), s["sigma"] = matrix(an.morris->sigma, Q);
    d["morris"] = s;
  }
  if (!an.age.empty()) {
    pb::dict c;
    c["age"] = array(an.age), c["sex"] = an.sex;
    for (size_t k = 0; k < an.covariate_params.size(); ++k) c[pb::str(an.covariate_params[k])] = array(an.covariate_values[k]);
    d["covariates"] = c;
  }
  return d;
}

}  // namespace

void add_study(pb::module_& m) {
  m.def("study", &study_py, pb::arg("config"), pb::arg("text"), pb::arg("out"), pb::arg("force"), pb::arg("threads"),
        pb::arg("batch"), pb::arg("command"));
}

}  // namespace cvsid::py
