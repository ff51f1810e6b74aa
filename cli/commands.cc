#include "cli/commands.h"

#include <exception>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>
#include <spdlog/spdlog.h>

#include "cli/albedo_commands.h"
#include "cli/command_support.h"
#include "cli/model_commands.h"
#include "cli/render_commands.h"
#include "cli/replay_commands.h"
#include "cli/report/report.h"
#include "cli/setup_commands.h"
#include "daemon/logging.h"

namespace umbra {
namespace {

using cli_internal::Log;

// `umbra report` (cli/report.h): registered here, its one call of RunReport.
void AddReportCommand(CLI::App& app, std::function<int()>& run) {
  auto o = std::make_shared<ReportOptions>();
  auto* rep = app.add_subcommand("report", "error against run time for every solver, on path-traced frames with truth");
  rep->add_option("spec", o->spec, "report spec YAML (e.g. scenes/report/report.yaml)")
      ->required()
      ->check(CLI::ExistingFile);
  rep->add_option("-o,--output", o->output_dir, "output directory (results.csv, summary.md, plots)")->required();
  rep->add_flag("--skip-peer", o->skip_peer, "do not run the NumPy/SciPy peer");
  rep->add_option("--docs", o->docs_dir, "also write DOCS/BENCHMARKS.md and copy the plots to DOCS/benchmarks/");
  rep->add_flag("-q,--quiet", o->quiet, "no progress bar");
  rep->callback([o, &run] { run = [o] { return RunReport(*o); }; });
}

// Every `umbra` subcommand family, in the order `umbra --help` lists them.
using AddCommands = void (*)(CLI::App& app, std::function<int()>& run);
constexpr AddCommands kCommandFamilies[] = {
    AddModelCommands,   // build, inspect, diff, estimate
    AddRenderCommands,  // synth, render, assets
    AddCompareCommand,  // compare
    AddReportCommand,   // report
    AddSetupCommands,   // calibrate, align
    AddReplayCommands,  // replay
    AddAlbedoCommands,  // albedo
};

}  // namespace

int RunUmbra(const std::vector<std::string>& args) {
  CLI::App app{"umbra: a known object as a camera of its surroundings"};
  app.require_subcommand(1);
  std::string log_level;
  app.add_option("--log-level", log_level, "trace, debug, info, warn, error (default: SPDLOG_LEVEL or info)");
  std::function<int()> run;
  for (const AddCommands add : kCommandFamilies) add(app, run);

  std::vector<std::string> reversed(args.rbegin(), args.rend() - 1);
  try {
    app.parse(reversed);
  } catch (const CLI::ParseError& err) {
    return app.exit(err);
  }
  SetupLogging(log_level);
  try {
    return run ? run() : 2;
  } catch (const std::exception& err) {
    Log()->error("{}", err.what());
    return 1;
  }
}

}  // namespace umbra

