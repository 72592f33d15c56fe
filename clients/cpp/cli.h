// The command lines of omnid's binaries (omnid-server, omnid-cli, omnid-sim, omnid-bench) are
// CLI11 apps; this turns CLI11's parse errors into the project's convention: the message, a
// "did you mean" hint for a misspelled option, and exit status 2 (0 for --help).
#pragma once

#include <CLI/CLI.hpp>
#include <algorithm>
#include <iostream>
#include <string>
#include <vector>

#include "omnid_text.hpp"

namespace omnid::cli {

// The closest long option of `app` (and its chosen subcommands) to `arg`, or "".
inline std::string ClosestOption(const CLI::App& app, const std::string& arg) {
  std::string best;
  size_t best_d = 4;  // only near misses
  std::vector<const CLI::App*> apps{&app};
  for (const CLI::App* sub : app.get_subcommands()) apps.push_back(sub);
  for (const CLI::App* a : apps)
    for (const CLI::Option* o : a->get_options()) {
      for (const std::string& name : o->get_lnames()) {
        const size_t d = omnid::sdk::edit_distance(arg, "--" + name);
        if (d < best_d) best_d = d, best = "--" + name;
      }
    }
  return best;
}

// Prints a parse error the project's way and returns the exit status.
inline int Exit(const CLI::App& app, const CLI::ParseError& e, const std::string& program) {
  if (e.get_exit_code() == 0) {  // --help
    std::cout << app.help();
    return 0;
  }
  std::cerr << program << ": " << e.what() << "\n";
  std::vector<std::string> extras = app.remaining();
  for (const CLI::App* sub : app.get_subcommands())
    for (const std::string& x : sub->remaining()) extras.push_back(x);
  for (const std::string& extra : extras) {
    if (extra.rfind("--", 0) != 0) continue;
    const std::string hint = ClosestOption(app, extra.substr(0, extra.find('=')));
    if (!hint.empty())
      std::cerr << program << ": unknown option " << extra << ": did you mean " << hint << "?\n";
  }
  std::cerr << "Run with --help for the options.\n";
  return 2;
}

}  // namespace omnid::cli
