#include "service/status_pages.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <sstream>

#include "common/escape.h"

namespace omnid {
namespace {

constexpr const char* kColours[] = {"#1f77b4", "#d62728", "#2ca02c", "#ff7f0e",
                                    "#9467bd", "#8c564b", "#e377c2", "#17becf"};

std::string Fmt(const char* f, double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), f, v);
  return buf;
}

std::string Interval(double lo, double hi) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "[%.3f, %.3f]", lo, hi);
  return buf;
}

std::string E(const std::string& s) {
  return HtmlEscape(s);
}

std::string Head(const std::string& title) {
  return "<!doctype html><html><head><meta charset=\"utf-8\">"
         "<meta http-equiv=\"refresh\" content=\"2\"><title>" +
         E(title) +
         "</title><style>body{font:14px sans-serif;margin:1.5em;color:#222}"
         "table{border-collapse:collapse;margin:.5em 0 1.5em}"
         "td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}"
         "th{background:#f2f2f2}td.n{text-align:right;font-variant-numeric:tabular-nums}"
         "h2{margin-top:1.2em}.muted{color:#777}</style></head><body>";
}

// A table from header cells and rows of already-escaped cells; `numeric` columns align right.
std::string Table(const std::vector<std::string>& head,
                  const std::vector<std::vector<std::string>>& rows,
                  const std::vector<bool>& numeric = {}) {
  std::string t = "<table><tr>";
  for (const auto& h : head) t += "<th>" + E(h) + "</th>";
  t += "</tr>";
  for (const auto& r : rows) {
    t += "<tr>";
    for (size_t i = 0; i < r.size(); ++i)
      t += (i < numeric.size() && numeric[i] ? "<td class=\"n\">" : "<td>") + r[i] + "</td>";
    t += "</tr>";
  }
  return t + "</table>";
}

std::string Label(const CounterSample& s, const std::string& key) {
  auto it = s.labels.find(key);
  return it == s.labels.end() ? "" : it->second;
}

std::string PoliciesSection(const StatusView& v) {
  std::vector<std::vector<std::string>> rows;
  for (const auto& p : v.policies) {
    std::string experts;
    for (const auto& e : p.experts)
      experts += (experts.empty() ? "" : "<br>") + E(e.name) + " <span class=\"muted\">(" +
                 E(e.model) + ", " + E(e.plugin) + ", " + E(e.family) + (e.vjp ? ", vjp" : "") +
                 ")</span>";
    rows.push_back(
        {E(p.name), experts, E(p.sampler), E(p.composition), E(p.gates), E(p.real_time)});
  }
  return "<h2>Policies</h2>" + Table({"policy", "experts (model, plugin, family)", "sampler",
                                      "composition", "gates", "real time"},
                                     rows);
}

std::string RobotsSection(const StatusView& v) {
  std::vector<RobotActivity> live;
  for (const auto& r : v.robots)
    if (v.now - r.unix_time < 60) live.push_back(r);
  std::sort(live.begin(), live.end(),
            [](const RobotActivity& a, const RobotActivity& b) { return a.robot_id < b.robot_id; });
  std::vector<std::vector<std::string>> rows;
  for (size_t i = 0; i < live.size() && i < 200; ++i)
    rows.push_back({E(live[i].robot_id), E(live[i].policy), live[i].stream ? "stream" : "unary",
                    Fmt("%.1f", v.now - live[i].unix_time)});
  return "<h2>Robots</h2><p><b>" + std::to_string(live.size()) +
         "</b> robots seen in the last 60 s, <b>" + std::to_string(v.sessions) +
         "</b> StreamPredict sessions open, <b>" + std::to_string(v.inflight) +
         "</b> requests in flight.</p>" +
         Table({"robot", "policy", "call", "seconds ago"}, rows, {false, false, false, true});
}

std::string LatencySection(const StatusView& v) {
  std::vector<std::vector<std::string>> rows;
  for (const auto& l : v.latencies)
    rows.push_back({E(l.policy), E(l.phase), std::to_string(l.count), Fmt("%.2f", l.mean_ms),
                    Fmt("%.2f", l.p50_ms), Fmt("%.2f", l.p95_ms), Fmt("%.2f", l.p99_ms)});
  std::map<std::string, double> answered;  // per policy: requests that finished OK
  for (const auto& r : v.requests)
    if (Label(r, "code") == "OK") answered[Label(r, "policy")] += r.value;
  std::vector<std::vector<std::string>> stages;
  for (const auto& s : v.stages) {
    const double n = answered[Label(s, "policy")];
    stages.push_back({E(Label(s, "policy")), E(Label(s, "stage")), Fmt("%.3f", s.value),
                      n > 0 ? Fmt("%.3f", 1000 * s.value / n) : "-"});
  }
  return "<h2>Latency</h2>" +
         Table({"policy", "phase", "requests", "mean ms", "p50 ms", "p95 ms", "p99 ms"}, rows,
               {false, false, true, true, true, true, true}) +
         "<h3>Where the time goes</h3>" +
         Table({"policy", "stage", "seconds in all", "ms per answered request"}, stages,
               {false, false, true, true});
}

std::string ErrorsSection(const StatusView& v) {
  std::map<std::string, double> by_code;
  for (const auto& r : v.requests) by_code[Label(r, "code")] += r.value;
  std::vector<std::vector<std::string>> codes;
  for (const auto& [code, n] : by_code) codes.push_back({E(code), Fmt("%.0f", n)});
  std::vector<std::vector<std::string>> recent;
  for (auto it = v.errors.rbegin(); it != v.errors.rend(); ++it)
    recent.push_back(
        {Fmt("%.0f", v.now - it->unix_time), E(it->policy), E(it->code), E(it->message)});
  return "<h2>Requests by code</h2>" + Table({"code", "requests"}, codes, {false, true}) +
         "<h3>Latest errors</h3>" +
         Table({"seconds ago", "policy", "code", "message"}, recent, {true, false, false, false});
}

double LogBeta(double a, double b) {
  return std::lgamma(a) + std::lgamma(b) - std::lgamma(a + b);
}

// The Beta(a, b) density on the grid x_k = (k + 0.5) / n.
std::vector<double> BetaDensity(double a, double b, int n) {
  std::vector<double> d(static_cast<size_t>(n));
  const double lb = LogBeta(a, b);
  for (int k = 0; k < n; ++k) {
    const double x = (k + 0.5) / n;
    d[size_t(k)] = std::exp((a - 1) * std::log(x) + (b - 1) * std::log1p(-x) - lb);
  }
  return d;
}

std::string PosteriorSvg(const ExperimentSummary& r) {
  const int n = 400, W = 620, H = 220, L = 40, B = 30;
  std::vector<std::vector<double>> dens;
  double top = 0;
  for (const auto& arm : r.arms) {
    dens.push_back(
        BetaDensity(1.0 + double(arm.successes), 1.0 + double(arm.episodes - arm.successes), n));
    top = std::max(top, *std::max_element(dens.back().begin(), dens.back().end()));
  }
  std::ostringstream s;
  s << "<svg id=\"posterior\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\""
    << H + 20 * int(dens.size())
    << "\" role=\"img\"><title>Beta posteriors of the success rates</title>"
    << "<line x1=\"" << L << "\" y1=\"" << H - B << "\" x2=\"" << W - 10 << "\" y2=\"" << H - B
    << "\" stroke=\"#444\"/>";
  for (int t = 0; t <= 10; ++t) {
    const double x = L + (W - 10 - L) * t / 10.0;
    s << "<text x=\"" << x << "\" y=\"" << H - B + 15
      << "\" font-size=\"10\" text-anchor=\"middle\">" << Fmt("%.1f", t / 10.0) << "</text>";
  }
  s << "<text x=\"" << (W + L) / 2 << "\" y=\"" << H - 2
    << "\" font-size=\"11\" text-anchor=\"middle\">success rate</text>";
  for (size_t a = 0; a < dens.size(); ++a) {
    s << "<polyline fill=\"none\" stroke-width=\"2\" stroke=\"" << kColours[a % 8]
      << "\" points=\"";
    for (int k = 0; k < n; ++k) {
      const double x = L + (W - 10 - L) * (k + 0.5) / n;
      const double y = (H - B) - (H - B - 10) * (top > 0 ? dens[a][size_t(k)] / top : 0);
      s << Fmt("%.1f", x) << "," << Fmt("%.1f", y) << " ";
    }
    s << "\"/><text x=\"" << L << "\" y=\"" << H + 16 + 20 * int(a) << "\" fill=\""
      << kColours[a % 8] << "\" font-size=\"12\">" << E(r.arms[a].name) << "</text>";
  }
  s << "</svg>";
  return s.str();
}

// Each arm's share of this replica's new assignments so far, at 60 points in time (cumulative,
// so early noise settles as the experiment runs).
std::string ShareSvg(const ExperimentView& v) {
  const int W = 620, H = 180, L = 40, B = 30, points = 60;
  if (v.history.size() < 2) return "<p class=\"muted\">No assignments on this replica yet.</p>";
  const double t0 = v.history.front().first, t1 = std::max(v.history.back().first, t0 + 1e-3);
  std::ostringstream s;
  s << "<svg id=\"share\" xmlns=\"http://www.w3.org/2000/svg\" width=\"" << W << "\" height=\"" << H
    << "\" role=\"img\"><title>Assignment share over time</title><line x1=\"" << L << "\" y1=\""
    << H - B << "\" x2=\"" << W - 10 << "\" y2=\"" << H - B << "\" stroke=\"#444\"/>"
    << "<text x=\"" << L - 6 << "\" y=\"" << H - B
    << "\" font-size=\"10\" text-anchor=\"end\">0</text>"
    << "<text x=\"" << L - 6 << "\" y=\"14\" font-size=\"10\" text-anchor=\"end\">1</text>"
    << "<text x=\"" << (W + L) / 2 << "\" y=\"" << H - 8
    << "\" font-size=\"11\" text-anchor=\"middle\">share of the assignments so far, over the last "
    << Fmt(t1 - t0 < 10 ? "%.1f" : "%.0f", t1 - t0) << " s (" << v.history.size()
    << " episodes)</text>";
  for (size_t a = 0; a < v.arms.size(); ++a) {
    s << "<polyline fill=\"none\" stroke-width=\"2\" stroke=\"" << kColours[a % 8]
      << "\" points=\"";
    size_t k = 0, mine = 0;
    for (int p = 1; p <= points; ++p) {
      const double until = t0 + (t1 - t0) * p / points;
      for (; k < v.history.size() && v.history[k].first <= until; ++k)
        mine += v.history[k].second == int(a) ? 1 : 0;
      if (k == 0) continue;
      const double x = L + (W - 10 - L) * double(p) / points;
      const double y = (H - B) - (H - B - 10) * double(mine) / double(k);
      s << Fmt("%.1f", x) << "," << Fmt("%.1f", y) << " ";
    }
    s << "\"/>";
  }
  s << "</svg>";
  return s.str();
}

std::string BanditState(const ExperimentSummary& r) {
  if (r.mode == "fixed") return "<p>Fixed split: each arm keeps its configured share.</p>";
  std::string s = "<p>Bandit (" + E(r.mode) + "): new episodes are assigned from the arms' " +
                  "Beta posteriors; ";
  for (int i = 0; i < int(r.arms.size()); ++i) {
    const auto& a = r.arms[size_t(i)];
    s += (i ? ", " : "") + E(a.name) + " Beta(" + std::to_string(1 + a.successes) + ", " +
         std::to_string(1 + a.episodes - a.successes) + ")";
  }
  return s + ".</p>";
}

}  // namespace

std::vector<double> ProbabilityBest(const std::vector<std::pair<int64_t, int64_t>>& arms) {
  const int n = 2000;
  std::vector<std::vector<double>> pdf, cdf;
  for (const auto& [s, t] : arms) {
    pdf.push_back(BetaDensity(1.0 + double(s), 1.0 + double(t - s), n));
    std::vector<double> c(static_cast<size_t>(n));
    double acc = 0;
    for (int k = 0; k < n; ++k) {
      acc += pdf.back()[size_t(k)] / n;
      c[size_t(k)] = acc;
    }
    for (double& v : c) v /= acc;  // normalize the grid's sum
    cdf.push_back(std::move(c));
  }
  std::vector<double> p(arms.size(), 0.0);
  for (size_t i = 0; i < arms.size(); ++i) {
    double mass = 0, sum = 0;
    for (int k = 0; k < n; ++k) {
      double others = 1;
      for (size_t j = 0; j < arms.size(); ++j)
        if (j != i) others *= cdf[j][size_t(k)];
      sum += pdf[i][size_t(k)] * others;
      mass += pdf[i][size_t(k)];
    }
    p[i] = mass > 0 ? sum / mass : 0;
  }
  double total = 0;
  for (double v : p) total += v;
  for (double& v : p) v = total > 0 ? v / total : 0;
  return p;
}

std::string RenderStatusPage(const StatusView& v) {
  std::string links;
  for (const auto& e : v.experiments)
    links += "<li><a href=\"/experiments/" + E(e) + "\">" + E(e) + "</a></li>";
  return Head("omnid-server status") + "<h1>omnid-server</h1><p>Configuration generation <b>" +
         std::to_string(v.generation) + "</b>, " + (v.serving ? "SERVING" : "NOT_SERVING") +
         ". <a href=\"/metrics\">/metrics</a></p>" + PoliciesSection(v) + RobotsSection(v) +
         LatencySection(v) + ErrorsSection(v) + "<h2>Experiments</h2><ul>" +
         (links.empty() ? "<li class=\"muted\">none configured</li>" : links) +
         "</ul></body></html>\n";
}

std::string RenderExperimentPage(const ExperimentView& v) {
  const ExperimentSummary& r = v.report;
  std::vector<std::pair<int64_t, int64_t>> st;
  for (const auto& a : r.arms) st.emplace_back(a.successes, a.episodes);
  const std::vector<double> best = ProbabilityBest(st);
  std::vector<std::vector<std::string>> rows;
  for (int i = 0; i < int(r.arms.size()); ++i) {
    const auto& a = r.arms[size_t(i)];
    rows.push_back({"<span style=\"color:" + std::string(kColours[i % 8]) + "\">&#9632;</span> " +
                        E(a.name) + (a.name == r.control_arm ? " (control)" : ""),
                    std::to_string(a.episodes), std::to_string(a.successes),
                    Fmt("%.3f", a.success_rate), Interval(a.ci95_low, a.ci95_high),
                    Fmt("%.3f", a.mean_reward), Fmt("%.3f", a.traffic_share),
                    Fmt("%.3f", best[size_t(i)]), Fmt("%.4f", a.p_value_vs_control),
                    Fmt("%.1f", a.latency_p50_ms)});
  }
  return Head("experiment " + r.name) +
         "<p><a href=\"/status\">&larr; status</a></p><h1>Experiment " + E(r.name) +
         "</h1><p>Policy <b>" + E(r.policy) + "</b>, mode <b>" + E(r.mode) +
         "</b>, control arm <b>" + E(r.control_arm) + "</b>.</p>" +
         Table({"arm", "episodes", "successes", "rate", "Wilson 95%", "mean reward", "traffic",
                "P(best)", "p vs control", "p50 ms"},
               rows, {false, true, true, true, true, true, true, true, true, true}) +
         "<h2>Posteriors</h2>" + PosteriorSvg(r) + "<h2>Assignment share over time</h2>" +
         ShareSvg(v) + "<h2>Assignment</h2>" + BanditState(r) + "</body></html>\n";
}

}  // namespace omnid
