// omnid-sim: the MuJoCo tabletop client. Commands: demos, rollout, render, sweep, ab (one file
// each beside this one; options.h holds the option groups they share).
#include <iostream>
#include <stdexcept>

#include "cli.h"
#include "options.h"

int main(int argc, char** argv) {
  namespace sc = omnid::sim::cli;
  CLI::App app{"omnid-sim: the MuJoCo tabletop client (demos, rollouts, sweeps, A/B runs)"};
  app.require_subcommand(1);
  sc::Command run;
  sc::AddDemos(&app, &run);
  sc::AddRollout(&app, &run);
  sc::AddRender(&app, &run);
  sc::AddSweep(&app, &run);
  sc::AddAb(&app, &run);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return omnid::cli::Exit(app, e, "omnid-sim");
  }
  try {
    return run ? run() : 2;
  } catch (const std::invalid_argument& e) {
    std::cerr << "omnid-sim: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "omnid-sim: " << e.what() << "\n";
    return 1;
  }
}
