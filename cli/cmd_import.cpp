// `cvsid import wfdb RECORD [--channel NAME] [--out F.csv] [--cohort-dir DIR --age A --sex S
// [--patient-id ID] [--protocol P | --workload-channel NAME]] [--signals S.h5] [quality options]`:
// per-beat SBP/DBP/MAP/HR of a WFDB record's arterial pressure channel (data/wfdb.hpp,
// data/abp_beats.hpp) as a CSV, and/or a fittable cohort row (data/wfdb_import.hpp), and/or
// every decoded signal with the judged beats as /record (cli/wfdb_signals.hpp).
// `cvsid import uci-heart FILE --out DIR [--database NAME] [--missing-proto assume|skip]`: a cohort
// manifest + per-patient
// inputs and measurements from a UCI heart 76-attribute file (data/uci_heart.hpp); skipped
// patients and the reason for each are listed in DIR/import_report.csv.
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <utility>
#include <fstream>
#include <memory>
#include <optional>

#include "cli/commands.hpp"
#include "cli/wfdb_signals.hpp"
#include "base/error.hpp"
#include "data/output_files.hpp"
#include "data/protocols.hpp"
#include "data/uci_heart.hpp"
#include "data/wfdb.hpp"
#include "data/wfdb_import.hpp"
#include "results/output_file.hpp"
#include "results/schema.hpp"

namespace cvsid::cli {

namespace {

// WfdbImportOptions field -> the `import wfdb` option that sets it (the beat-quality rules are
// data::kBeatRules), so that a rule violation names what the user typed.
constexpr std::pair<const char*, const char*> kWfdbOptionOf[] = {
    {"hr_smooth_s", "--hr-smooth"}, {"age", "--age"}, {"sex", "--sex"}, {"site", "--site"}};

// Runs an options struct's validate(); its message names the struct's field, which is translated
// to the option the user typed: "BeatOptions: max_hr_bpm=10 must be ..." -> "import wfdb:
// --max-hr=10 must be ...".
template <class Options>
void validate_as_options(const Options& o) {
  try {
    o.validate();
  } catch (const InputError& e) {
    std::string m = e.what();
    if (const auto colon = m.find(": "); colon != std::string::npos) {
      const std::string rest = m.substr(colon + 2);
      for (const auto& [field, option] : kWfdbOptionOf) {
        const std::string f = std::string(field) + "=";
        if (rest.rfind(f, 0) == 0) throw InputError("import wfdb: " + std::string(option) + "=" + rest.substr(f.size()));
      }
    }
    throw InputError(data::beat_rule_message(m, "import wfdb: ",
                                             [](const data::BeatRule& r) { return "--" + std::string(r.option); }));
  }
}

}  // namespace

void add_import(CLI::App& app, Common& common) {
  auto* sub = app.add_subcommand("import", "convert recorded data into cvsid's CSV formats");
  sub->require_subcommand(1);

  auto* w = sub->add_subcommand("wfdb", "per-beat SBP/DBP/MAP/HR from a WFDB record's arterial pressure channel");
  struct WfdbArgs {
    std::string rec, out, cohort_dir, sex, protocol, signals;
    data::WfdbImportOptions o;
  };
  auto a = std::make_shared<WfdbArgs>();
  auto& o = a->o;
  auto& q = o.beats;
  w->add_option("record", a->rec, "record path without extension (dir/name), multi-segment records included")->required();
  w->add_option("--channel", o.channel,
                "signal description of the arterial pressure channel (default: the first of ABP, ART, AOBP, BP, "
                "IABP, AO, FAP, UAP, RAD present, any case)");
  w->add_option("--out", a->out, "output CSV: time_s,sbp_mmHg,dbp_mmHg,map_mmHg,hr_bpm");
  w->add_option("--cohort-dir", a->cohort_dir,
                "write <id>_measurements.csv, <id>_inputs.csv and append a row to DIR/patients.csv");
  w->add_option("--signals", a->signals,
                "also write every decoded signal (physical units, NaN = no data) and the judged beats to this "
                "results file (/record)");
  w->add_option("--patient-id", o.patient_id, "manifest patient_id (default: the record name)");
  w->add_flag("--force", o.force, "replace output files that are not cvsid import outputs of their kind");
  w->add_option("--age", o.age, "patient age in years (required with --cohort-dir)");
  w->add_option("--sex", a->sex, "M or F (required with --cohort-dir)");
  w->add_option("--site", o.site, "measurement site ao or sa (default ao)");
  w->add_option("--protocol", a->protocol, "workload from a built-in protocol (rest, walk, run, bruce) from t = 0");
  w->add_option("--workload-channel", o.workload_channel, "workload from a signal of the record (values in [0,1])");
  w->add_option("--hr-smooth", o.hr_smooth_s, "HR moving-average window of the inputs file in s (default 10)");
  for (const data::BeatRule& r : data::kBeatRules)
    std::visit([&](auto member) { w->add_option("--" + std::string(r.option), q.*member, std::string(r.help)); }, r.member);
  w->callback([a, &common] {
    if (a->out.empty() && a->cohort_dir.empty() && a->signals.empty()) {
      throw InputError("import wfdb: give --out, --cohort-dir, --signals or several");
    }
    auto& o = a->o;
    validate_as_options(o.beats);
    // --out: locked and checked before the record is read; written beside it and renamed into place
    // when complete (data/output_files.hpp).
    std::optional<data::OutputFiles> files;
    std::string tmp;
    if (!a->out.empty()) {
      files.emplace(data::record_files(a->rec), o.force);
      tmp = files->stage(a->out, "time_s,sbp_mmHg,dbp_mmHg,map_mmHg,hr_bpm", true).string();
    }
    std::optional<results::Output> signals;  // --signals: results::Output's rules, checked before reading too
    if (!a->signals.empty()) {
      signals.emplace(results::OutputSpec{a->signals, std::string(results::schema::kRecord), data::record_files(a->rec),
                                          o.force});
    }
    data::InputSeries proto;
    if (!a->cohort_dir.empty()) {  // the cohort's arguments are checked before the record is read
      if (std::isnan(o.age)) throw InputError("import wfdb: --age is required with --cohort-dir (the manifest needs it)");
      if (a->sex.empty()) throw InputError("import wfdb: --sex is required with --cohort-dir (the manifest needs it)");
      if (a->sex != "M" && a->sex != "F") throw InputError("import wfdb: --sex='" + a->sex + "' must be M or F");
      o.sex = a->sex.front();
      if (!a->protocol.empty() && !o.workload_channel.empty()) {
        throw InputError("import wfdb: --protocol and --workload-channel are exclusive");
      }
      if (!a->protocol.empty()) proto = data::protocol_by_name(a->protocol);
      validate_as_options(o);
    }
    const data::WfdbRecord rec = data::read_wfdb(std::filesystem::path(a->rec), o.read);
    data::BeatSeries b;
    std::string channel;
    std::vector<std::string> warnings;
    if (!a->cohort_dir.empty()) {
      data::WfdbImportResult r = data::import_wfdb_to_cohort(rec, std::filesystem::path(a->rec), a->cohort_dir, o,
                                                             a->protocol.empty() ? nullptr : &proto);
      b = std::move(r.beats);
      channel = r.channel;
      warnings = r.warnings;
      std::fprintf(stderr, "cvsid import wfdb: patient %s -> %s (%zu rows), %s, %s\n", r.patient_id.c_str(),
                   r.manifest.string().c_str(), r.manifest_rows, r.inputs.string().c_str(),
                   r.measurements.string().c_str());
    } else if (!a->out.empty() || !(channel = signals_channel(rec, o.channel)).empty()) {
      channel = data::pressure_channel(rec, o.channel).name;
      b = data::record_beats(rec, channel, o.beats);
      warnings = rec.warnings;
    } else {
      warnings = rec.warnings;
      std::fprintf(stderr, "cvsid import wfdb: record %s has no arterial pressure channel in mmHg: signals only, "
                           "no beats (choose one with --channel)\n", rec.name.c_str());
    }
    std::optional<results::File> signals_file;  // written now, renamed into place with the other outputs below
    if (signals) {
      signals_file = signals->create({CVSID_VERSION, common.command_line, record_config(a->rec, channel, o.beats), {}});
      results::write_record(*signals_file, record_table(rec, channel.empty() ? nullptr : &b, channel));
    }
    for (const auto& x : warnings) std::fprintf(stderr, "cvsid: warning: %s\n", x.c_str());
    if (files) {
      std::ofstream os(tmp, std::ios::binary | std::ios::trunc);
      if (!os) throw InputError(tmp + ": cannot create output file");
      os << "# per-beat readings of " << a->rec << " channel " << channel << " (cvsid import wfdb)\n";
      os << "time_s,sbp_mmHg,dbp_mmHg,map_mmHg,hr_bpm\n";
      char line[160];
      for (size_t k = 0; k < b.time_s.size(); ++k) {
        std::snprintf(line, sizeof line, "%.4f,%.2f,%.2f,%.2f,%.2f\n", b.time_s[k], b.sbp_mmHg[k], b.dbp_mmHg[k],
                      b.map_mmHg[k], b.hr_bpm[k]);
        os << line;
      }
      os.close();
      if (!os) throw LibraryError(tmp + ": write failed; " + a->out + " is unchanged");
      files->commit();
    }
    if (signals) {
      signals->commit(*signals_file);
      std::fprintf(stderr, "cvsid import wfdb: %zu signals of record %s -> %s\n", rec.signals.size(), rec.name.c_str(),
                   signals->target().c_str());
    }
    if (channel.empty()) return;
    const auto& x = b.rejected;
    std::fprintf(stderr,
                 "cvsid import wfdb: channel %s: %zu beats of %zu onsets; rejected %zu: clipped %zu, flat %zu, "
                 "pressure %zu, pulse %zu, hr %zu, jump %zu; gaps %zu (%.1f s)%s%s\n",
                 channel.c_str(), b.time_s.size(), b.n_onsets, b.n_rejected, x.clipped, x.flat, x.pressure, x.pulse,
                 x.hr, x.jump, x.gap, x.gap_s, a->out.empty() ? "" : " -> ", a->out.c_str());
  });

  auto* u = sub->add_subcommand("uci-heart", "cohort manifest + inputs/measurements from the UCI heart database");
  auto file = std::make_shared<std::string>();
  auto dir = std::make_shared<std::string>();
  u->add_option("file", *file, "76-attribute file, e.g. data/sets/uci_heart/cleveland.data")->required();
  u->add_option("--out", *dir, "output directory (patients.csv, <id>_inputs.csv, <id>_measurements.csv, import_report.csv)")
      ->required();
  auto uo = std::make_shared<data::UciImportOptions>();
  u->add_option("--database", uo->database,
                "cleveland, hungarian, switzerland or long-beach-va: sets the id prefix UCI/HUN/SWI/VAL "
                "(default: from the file name, else cleveland)")
      ->check(CLI::IsMember({"cleveland", "hungarian", "switzerland", "long-beach-va"}));
  add_choice(u, "--missing-proto", uo->missing_proto,
             "a record without proto: assume (the database's protocol, noted in the report; default) or skip");
  u->add_flag("--force", uo->force, "replace files in --out that are not cvsid import outputs of their kind");
  u->callback([file, dir, uo] {
    const data::UciImportSummary s = data::import_uci_heart(*file, *dir, *uo);
    std::string protos;
    for (const auto& [name, n] : s.by_protocol) protos += (protos.empty() ? "" : ", ") + name + " " + std::to_string(n);
    std::fprintf(stderr,
                 "cvsid import uci-heart: %s: %zu records, %zu imported (%s), %zu skipped (reasons in %s; notes on %zu "
                 "imported) -> %s\n",
                 s.database.c_str(), s.records, s.imported, protos.c_str(), s.skipped, s.report.string().c_str(),
                 s.notes.size(), s.manifest.string().c_str());
  });
}

}  // namespace cvsid::cli
