#include "experiment/experiment.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <future>
#include <thread>

#include "policy_fixture.h"

namespace omnid {
namespace {

TEST(StableHash, IsFnv1a64) {
  EXPECT_EQ(StableHash(""), 14695981039346656037ull);
  EXPECT_EQ(StableHash("a"), 0xaf63dc4c8601ec8cull);
}

// A simulated two-armed problem with known success rates.
std::vector<int64_t> Simulate(BanditMode mode, double p0, double p1, int episodes, uint64_t seed) {
  std::vector<ArmStats> stats(2);
  std::mt19937_64 rng(seed), env(seed + 1);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<int64_t> late(2, 0);
  for (int i = 0; i < episodes; ++i) {
    const int arm = ChooseArm(mode, stats, 0.1, 0.05, rng);
    const bool success = u(env) < (arm == 0 ? p0 : p1);
    stats[size_t(arm)].episodes += 1;
    stats[size_t(arm)].successes += success;
    if (i >= episodes / 2) late[size_t(arm)] += 1;
  }
  return late;
}

TEST(Bandit, ThompsonSamplingMovesTrafficToTheBetterArm) {
  const auto late = Simulate(BanditMode::kThompson, 0.3, 0.7, 400, 1);
  EXPECT_GT(double(late[1]) / 200.0, 0.8) << late[0] << " vs " << late[1];
}

TEST(Bandit, EpsilonGreedyMovesTrafficToTheBetterArm) {
  const auto late = Simulate(BanditMode::kEpsilonGreedy, 0.7, 0.3, 400, 2);
  EXPECT_GT(double(late[0]) / 200.0, 0.8) << late[0] << " vs " << late[1];
}

TEST(Bandit, EveryArmKeepsItsExplorationFloor) {
  std::vector<ArmStats> stats(2);
  stats[0] = {1000, 0, 0, 1000};    // hopeless
  stats[1] = {1000, 990, 0, 1000};  // excellent
  std::mt19937_64 rng(3);
  int worse = 0;
  for (int i = 0; i < 10000; ++i)
    worse += ChooseArm(BanditMode::kThompson, stats, 0.1, 0.05, rng) == 0;
  EXPECT_NEAR(worse / 10000.0, 0.05, 0.01);  // min_exploration * 2 arms, half of it to arm 0
}

std::string Write(const std::string& name, const std::string& text) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("omnid_exp_test_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  std::ofstream(dir / name) << text;
  return (dir / name).string();
}

TEST(ExperimentConfig, SplitsMustSumToOneHundred) {
  const std::string f = Write("bad_split.yaml",
                              "name: e\npolicy: gab\narms:\n  a: {weights: {ga: 1}, split: 30}\n"
                              "  b: {weights: {gb: 1}, split: 30}\n");
  ExperimentConfig c;
  Status s = LoadExperimentConfig(f, &c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("key 'split': the arms' splits sum to 60"), std::string::npos)
      << s.message();
}

TEST(ExperimentConfig, AnArmNeedsExactlyOneWeighting) {
  const std::string f =
      Write("two_kinds.yaml",
            "name: e\npolicy: gab\narms:\n  a: {weights: {ga: 1}, profile: a_only}\n"
            "  b: {weights: {gb: 1}}\n");
  ExperimentConfig c;
  Status s = LoadExperimentConfig(f, &c);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("key 'arms.a': expected exactly one of weights, profile or gate"),
            std::string::npos)
      << s.message();
}

TEST(Experiment, ArmsAreCheckedAgainstThePolicy) {
  auto policy = test::MustLoad("policies/gab.yaml");
  const std::string f =
      Write("bad_profile.yaml",
            "name: e\npolicy: gab\narms:\n  a: {profile: nope}\n  b: {weights: {gb: 1}}\n");
  ExperimentConfig c;
  ASSERT_TRUE(LoadExperimentConfig(f, &c).ok());
  Experiment e(c, policy);
  Status s = e.Validate();
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("key 'arms.a.profile': policy 'gab' has no profile 'nope'"),
            std::string::npos)
      << s.message();
}

TEST(Experiment, StickyAssignmentDependsOnlyOnSaltAndRobot) {
  auto policy = test::MustLoad("policies/gab.yaml");
  const std::string f =
      Write("sticky.yaml",
            "name: e\npolicy: gab\nsalt: s1\narms:\n  a: {weights: {ga: 1}, split: 50}\n"
            "  b: {weights: {gb: 1}, split: 50}\n");
  ExperimentConfig c;
  ASSERT_TRUE(LoadExperimentConfig(f, &c).ok());
  std::unique_ptr<OutcomeStore> s1, s2;
  ASSERT_TRUE(OutcomeStore::OpenSqlite(":memory:", &s1).ok());
  ASSERT_TRUE(OutcomeStore::OpenSqlite(":memory:", &s2).ok());
  Experiment e1(c, policy), e2(c, policy);  // two replicas
  ASSERT_TRUE(e1.Validate().ok());
  int differ = 0;
  for (int r = 0; r < 200; ++r) {
    int a1 = -1, a2 = -1, a3 = -1;
    ASSERT_TRUE(e1.Assign("robot" + std::to_string(r), "ep1", s1.get(), &a1).ok());
    ASSERT_TRUE(e1.Assign("robot" + std::to_string(r), "ep2", s1.get(), &a3).ok());
    ASSERT_TRUE(e2.Assign("robot" + std::to_string(r), "other", s2.get(), &a2).ok());
    EXPECT_EQ(a1, a2);
    EXPECT_EQ(a1, a3);
    differ += a1 == 1;
  }
  EXPECT_GT(differ, 70);
  EXPECT_LT(differ, 130);
}

// The episode map is bounded: past max_episodes the least recently used episode leaves memory,
// and its arm comes back from the store, so a bandit's episode keeps its arm.
TEST(Experiment, EvictedEpisodesKeepTheirArmFromTheStore) {
  auto policy = test::MustLoad("policies/gab.yaml");
  const std::string f =
      Write("bounded.yaml",
            "name: b\npolicy: gab\nmode: thompson\narms:\n  a: {weights: {ga: 1}}\n"
            "  b: {weights: {gb: 1}}\n");
  ExperimentConfig c;
  ASSERT_TRUE(LoadExperimentConfig(f, &c).ok());
  std::unique_ptr<OutcomeStore> store;
  ASSERT_TRUE(OutcomeStore::OpenSqlite(":memory:", &store).ok());
  ExperimentLimits limits;
  limits.max_episodes = 8;
  Metrics metrics;
  Experiment e(c, policy, limits, &metrics);
  std::vector<int> first(50);
  auto robot = [](int i) {
    return std::string("robot-") + std::to_string(i);
  };  // (GCC 12's -Wrestrict)
  for (int i = 0; i < 50; ++i)
    ASSERT_TRUE(e.Assign(robot(i), "ep", store.get(), &first[size_t(i)]).ok());
  EXPECT_EQ(e.cached_episodes(), 8u);
  for (int i = 0; i < 50; ++i) {
    int again = -1;
    ASSERT_TRUE(e.Assign(robot(i), "ep", store.get(), &again).ok());
    EXPECT_EQ(again, first[size_t(i)]) << "episode " << i;
  }
  EXPECT_EQ(e.cached_episodes(), 8u);
  // An outcome of an evicted episode is still counted under its arm.
  OutcomeReport r;
  r.experiment = "b";
  r.robot_id = robot(0);
  r.episode_id = "ep";
  r.success = true;
  r.reward = 1;
  OutcomeAck out;
  int arm = -1;
  ASSERT_TRUE(e.Report(r, store.get(), &out, &arm).ok());
  EXPECT_EQ(arm, first[0]);
}

// A store whose lookups for robot "stuck" block until released (a database round trip that
// hangs); everything else goes to an in-memory SQLite store.
class StuckStore : public OutcomeStore {
 public:
  explicit StuckStore(std::unique_ptr<OutcomeStore> inner) : inner_(std::move(inner)) {}
  Status Assign(const StoredAssignment& a, std::string* stored) override {
    return inner_->Assign(a, stored);
  }
  Status Lookup(const std::string& e, const std::string& robot, const std::string& episode,
                std::string* arm) override {
    if (robot == "stuck") {
      entered.set_value();
      release.get_future().wait();
    }
    return inner_->Lookup(e, robot, episode, arm);
  }
  Status Record(const StoredOutcome& o, const std::string& m, bool* duplicate) override {
    return inner_->Record(o, m, duplicate);
  }
  Status Totals(const std::string& e, std::map<std::string, ArmTotals>* out) override {
    return inner_->Totals(e, out);
  }
  bool shared() const override { return inner_->shared(); }
  std::promise<void> entered, release;

 private:
  std::unique_ptr<OutcomeStore> inner_;
};

// The experiment's lock is not held across the store: while one robot's assignment waits on a
// store that does not answer, other robots are assigned (cached or new) and outcomes reported.
TEST(Experiment, AStoreThatHangsForOneRobotDoesNotStallTheOthers) {
  auto policy = test::MustLoad("policies/gab.yaml");
  const std::string f =
      Write("hang.yaml",
            "name: h\npolicy: gab\nmode: thompson\narms:\n  a: {weights: {ga: 1}}\n"
            "  b: {weights: {gb: 1}}\n");
  ExperimentConfig c;
  ASSERT_TRUE(LoadExperimentConfig(f, &c).ok());
  std::unique_ptr<OutcomeStore> inner;
  ASSERT_TRUE(OutcomeStore::OpenSqlite(":memory:", &inner).ok());
  StuckStore store(std::move(inner));
  Experiment e(c, policy);
  int cached = -1;
  ASSERT_TRUE(e.Assign("early", "ep", &store, &cached).ok());
  auto stuck = std::async(std::launch::async, [&] {
    int arm = -1;
    return e.Assign("stuck", "ep", &store, &arm);
  });
  store.entered.get_future().wait();  // "stuck" is inside the store now
  auto others = std::async(std::launch::async, [&] {
    int again = -1, fresh = -1, arm = -1;
    bool ok = e.Assign("early", "ep", &store, &again).ok() && again == cached;
    ok = ok && e.Assign("new-robot", "ep", &store, &fresh).ok();
    OutcomeReport r;
    r.experiment = "h";
    r.robot_id = "early";
    r.episode_id = "ep";
    r.success = true;
    r.reward = 1;
    OutcomeAck ack;
    ok = ok && e.Report(r, &store, &ack, &arm).ok() && arm == cached;
    return ok;
  });
  // A deadlock shows as a wait that never ends; 60 s is a bound on a hang, not a speed.
  const bool done = others.wait_for(std::chrono::seconds(60)) == std::future_status::ready;
  store.release.set_value();
  ASSERT_TRUE(done) << "other robots waited on the stuck store";
  EXPECT_TRUE(others.get());
  EXPECT_TRUE(stuck.get().ok());
}

// Two replicas on one store: the first to assign an episode decides its arm for both.
TEST(Experiment, TheFirstReplicaToAssignAnEpisodeWins) {
  auto policy = test::MustLoad("policies/gab.yaml");
  const std::string f = Write("shared.yaml",
                              "name: s\npolicy: gab\nmode: epsilon_greedy\nepsilon: 1.0\narms:\n"
                              "  a: {weights: {ga: 1}}\n  b: {weights: {gb: 1}}\n");
  ExperimentConfig c;
  ASSERT_TRUE(LoadExperimentConfig(f, &c).ok());
  const std::string db = ::testing::TempDir() + "/shared_store.sqlite";
  std::remove(db.c_str());
  std::unique_ptr<OutcomeStore> s1, s2;
  ASSERT_TRUE(OutcomeStore::OpenSqlite(db, &s1).ok());
  ASSERT_TRUE(OutcomeStore::OpenSqlite(db, &s2).ok());
  Experiment e1(c, policy), e2(c, policy);
  for (int i = 0; i < 40; ++i) {
    int a1 = -1, a2 = -1;
    const std::string robot = std::string("robot-") + std::to_string(i);
    ASSERT_TRUE(e1.Assign(robot, "ep", s1.get(), &a1).ok());
    ASSERT_TRUE(
        e2.Assign(robot, "ep", s2.get(), &a2).ok());  // a random draw of its own, unless stored
    EXPECT_EQ(a1, a2) << robot;
  }
}

// A store other processes write to as well: SQLite on one file, two handles, seen as shared.
class SharedFile : public OutcomeStore {
 public:
  explicit SharedFile(std::unique_ptr<OutcomeStore> s) : s_(std::move(s)) {}
  Status Assign(const StoredAssignment& a, std::string* stored) override {
    return s_->Assign(a, stored);
  }
  Status Lookup(const std::string& e, const std::string& r, const std::string& ep,
                std::string* arm) override {
    return s_->Lookup(e, r, ep, arm);
  }
  Status Record(const StoredOutcome& o, const std::string& m, bool* duplicate) override {
    return s_->Record(o, m, duplicate);
  }
  Status Totals(const std::string& e, std::map<std::string, ArmTotals>* out) override {
    return s_->Totals(e, out);
  }
  bool shared() const override { return true; }

 private:
  std::unique_ptr<OutcomeStore> s_;
};

// How many of `n` new episodes replica `e` sends to arm b.
int NewEpisodesOnB(Experiment& e, OutcomeStore* store, const std::string& tag, int n) {
  int on_b = 0;
  for (int i = 0; i < n; ++i) {
    int arm = -1;
    EXPECT_TRUE(e.Assign(tag + std::to_string(i), "ep", store, &arm).ok());
    on_b += arm == 1;
  }
  return on_b;
}

// The staleness bound: a bandit's choice on one replica uses every replica's outcomes as of at
// most refresh_s ago (plus a GetExperiment, which reads them at once). Replica 2 learns that arm
// b always succeeds; replica 1 keeps its old view within the bound and follows once it refreshes.
TEST(Experiment, BanditsLearnFromOtherReplicasWithinRefreshS) {
  auto policy = test::MustLoad("policies/gab.yaml");
  const std::string f = Write("stale.yaml",
                              "name: t\npolicy: gab\nmode: thompson\narms:\n"
                              "  a: {weights: {ga: 1}}\n  b: {weights: {gb: 1}}\n");
  ExperimentConfig c;
  ASSERT_TRUE(LoadExperimentConfig(f, &c).ok());
  const std::string db = ::testing::TempDir() + "/stale_store.sqlite";
  std::remove(db.c_str());
  std::unique_ptr<OutcomeStore> h1, h2, h3;
  ASSERT_TRUE(OutcomeStore::OpenSqlite(db, &h1).ok());
  ASSERT_TRUE(OutcomeStore::OpenSqlite(db, &h2).ok());
  ASSERT_TRUE(OutcomeStore::OpenSqlite(db, &h3).ok());
  SharedFile s1(std::move(h1)), s2(std::move(h2)), s3(std::move(h3));
  ExperimentLimits hour, every;
  hour.refresh_s = 3600;
  every.refresh_s = 0;
  Experiment stale(c, policy, hour), learner(c, policy), fresh(c, policy, every);
  int first = -1;
  ASSERT_TRUE(stale.Assign("early", "ep", &s1, &first).ok());  // reads the (empty) totals now
  for (int i = 0; i < 200; ++i) {
    const std::string robot = "r2-" + std::to_string(i);
    int arm = -1;
    ASSERT_TRUE(learner.Assign(robot, "ep", &s2, &arm).ok());
    OutcomeReport r;
    r.experiment = "t";
    r.robot_id = robot;
    r.episode_id = "ep";
    r.success = arm == 1;
    r.reward = arm == 1 ? 1 : 0;
    OutcomeAck out;
    ASSERT_TRUE(learner.Report(r, &s2, &out, &arm).ok());
  }
  // Within the bound: replica 1 still draws from its old (empty) posterior, about half to b.
  const int within = NewEpisodesOnB(stale, &s1, "stale-", 100);
  EXPECT_GT(within, 25);
  EXPECT_LT(within, 75);
  // refresh_s 0: every new episode's draw reads the shared totals, so b gets nearly all.
  EXPECT_GT(NewEpisodesOnB(fresh, &s3, "fresh-", 100), 85);
  // A refresh (what GetExperiment and an expired bound do) brings replica 1 up to date.
  ASSERT_TRUE(stale.Refresh(&s1).ok());
  EXPECT_GT(NewEpisodesOnB(stale, &s1, "after-", 100), 85);
  const auto report = stale.Summary();
  int64_t episodes = 0;
  for (const auto& arm : report.arms) episodes += arm.episodes;
  EXPECT_EQ(episodes, 200);  // every replica's outcomes, each counted once
}

}  // namespace
}  // namespace omnid
