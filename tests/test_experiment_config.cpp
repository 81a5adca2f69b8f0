// Grid configs (include/qshape/experiment/experiment_config.hpp): a valid grid expands
// into the expected runs with resolved settings; every bad config is an
// error naming file:line and the problem; the shipped grids parse.
#include "qshape/experiment/experiment_config.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <string>

#include "test_support.hpp"

namespace qshape {
namespace {

using qshape::testing::expect_error;

class GridConfigTest : public qshape::testing::TempDirTest {
 protected:
  // Writes `text` to <dir>/grid.toml and loads it.
  GridConfig load(const std::string& text) {
    const auto path = file("grid.toml");
    std::ofstream(path) << text;
    return load_grid_config(path);
  }
  // Expects loading `text` to fail with "grid.toml:<line>: " and every one of `parts`.
  void expect_bad(const std::string& text, int line, std::initializer_list<std::string> parts) {
    SCOPED_TRACE(text);
    std::vector<std::string> all{"grid.toml:" + std::to_string(line) + ": "};
    all.insert(all.end(), parts.begin(), parts.end());
    try {
      load(text);
      ADD_FAILURE() << "no exception thrown";
    } catch (const std::invalid_argument& error) {
      const std::string message = error.what();
      for (const auto& part : all) EXPECT_NE(message.find(part), std::string::npos) << message;
    }
  }
};

// Line numbers of this text are used by the tests below.
const std::string kHeader =
    "[grid]\n"                  // 1
    "seeds = 2\n"               // 2
    "[evaluation]\n"            // 3
    "eval_freq = 5000\n"        // 4
    "eval_episodes = 7\n";      // 5
const std::string kDqnCell =
    "[[cell]]\n"                              // 6
    "algo = \"dqn\"\n"                        // 7
    "source_task = \"acrobot\"\n"             // 8
    "target_task = \"acrobot-restricted\"\n"  // 9
    "preset = \"zoo\"\n"                      // 10
    "source_steps = 3000\n"                   // 11
    "target_steps = 2000\n"                   // 12
    "methods = [\"scratch\", \"shaping\"]\n"; // 13

TEST_F(GridConfigTest, ValidGridExpandsIntoRuns) {
  const GridConfig grid = load(kHeader + kDqnCell +
                               "[cell.overrides]\n"           // 14
                               "learning_rate = 0.001\n"      // 15
                               "net_arch = [32, 32]\n"        // 16
                               "[cell.target_overrides]\n"    // 17
                               "learning_starts = 100\n"      // 18
                               "[[cell]]\n"                   // 19
                               "name = \"td3-quick\"\n"       // 20
                               "algo = \"td3\"\n"
                               "source_task = \"pendulum\"\n"
                               "target_task = \"pendulum-disjoint\"\n"
                               "preset = \"rltools\"\n"
                               "source_steps = 1000\n"
                               "target_steps = 500\n");
  EXPECT_EQ(grid.name, "grid");  // the file's stem
  EXPECT_EQ(grid.seeds, (std::vector<std::uint64_t>{0, 1}));
  EXPECT_EQ(grid.evaluation.eval_freq, 5000);
  EXPECT_EQ(grid.z.episodes, 10);
  EXPECT_EQ(grid.z.policy, "greedy");
  EXPECT_NE(grid.text.find("td3-quick"), std::string::npos);
  ASSERT_EQ(grid.cells.size(), 2u);

  const CellSpec& dqn = grid.cells[0];
  EXPECT_EQ(dqn.name, "dqn:acrobot->acrobot-restricted");
  EXPECT_EQ(dqn.where, file("grid.toml").string() + ":6");
  EXPECT_EQ(dqn.methods, (std::vector<std::string>{"scratch", "shaping"}));
  ASSERT_EQ(dqn.overrides.size(), 2u);
  EXPECT_EQ(dqn.overrides[0].key, "learning_rate");
  EXPECT_EQ(dqn.overrides[1].value.where, file("grid.toml").string() + ":16");
  const auto& source = std::get<DqnConfig>(dqn.source_config);
  const auto& target = std::get<DqnConfig>(dqn.target_config);
  EXPECT_EQ(source.total_timesteps, 3000);
  EXPECT_EQ(target.total_timesteps, 2000);
  EXPECT_EQ(source.learning_rate, 0.001);  // overrides beat the preset (6.3e-4)
  EXPECT_EQ(target.net_arch, (std::vector<std::int64_t>{32, 32}));
  EXPECT_EQ(source.batch_size, 128);        // zoo preset
  EXPECT_EQ(source.learning_starts, 0);     // zoo preset
  EXPECT_EQ(target.learning_starts, 100);   // target_overrides
  EXPECT_EQ(source.eval_freq, 5000);        // [evaluation]
  EXPECT_EQ(target.eval_episodes, 7);

  const CellSpec& td3 = grid.cells[1];
  EXPECT_EQ(td3.name, "td3-quick");
  EXPECT_EQ(td3.methods, method_names());  // all four by default
  const auto& ac = std::get<ActorCriticConfig>(td3.target_config);
  EXPECT_EQ(ac.algo, "td3");
  EXPECT_EQ(ac.net_arch_actor, (std::vector<std::int64_t>{64, 64}));  // rltools
  EXPECT_EQ(ac.eval_freq, 5000);
  EXPECT_EQ(ac.total_timesteps, 500);
  EXPECT_NE(algo_config_toml(td3.target_config).find("total_timesteps = 500"), std::string::npos);

  // Sources first (cell by cell, seed by seed), then targets (cell, seed, method).
  // 2 cells x 2 seeds sources; targets 2 seeds x 2 methods + 2 seeds x 4 methods.
  ASSERT_EQ(grid.runs.size(), 4u + 4u + 8u);
  EXPECT_EQ(grid.runs[0].id, "dqn:acrobot->acrobot-restricted/source/seed0");
  EXPECT_EQ(grid.runs[1].id, "dqn:acrobot->acrobot-restricted/source/seed1");
  EXPECT_EQ(grid.runs[2].id, "td3-quick/source/seed0");
  EXPECT_EQ(grid.runs[4].id, "dqn:acrobot->acrobot-restricted/scratch/seed0");
  EXPECT_EQ(grid.runs[5].id, "dqn:acrobot->acrobot-restricted/shaping/seed0");
  EXPECT_EQ(grid.runs[6].id, "dqn:acrobot->acrobot-restricted/scratch/seed1");
  EXPECT_EQ(grid.runs[15].id, "td3-quick/direct+shaping/seed1");
  EXPECT_EQ(grid.runs[0].role, RunRole::Source);
  EXPECT_EQ(grid.runs[0].method, "source");
  EXPECT_EQ(grid.runs[0].task, "acrobot");
  EXPECT_EQ(grid.runs[0].source_run, 0u);
  EXPECT_EQ(grid.runs[6].role, RunRole::Target);
  EXPECT_EQ(grid.runs[6].task, "acrobot-restricted");
  EXPECT_EQ(grid.runs[6].seed, 1u);
  EXPECT_EQ(grid.runs[6].source_run, 1u);   // dqn source of seed 1
  EXPECT_EQ(grid.runs[15].source_run, 3u);  // td3 source of seed 1
  EXPECT_EQ(grid.runs[15].cell, 1u);
  EXPECT_EQ(grid.runs_of(RunRole::Source).size(), 4u);
  EXPECT_EQ(grid.runs_of(RunRole::Target).size(), 12u);
}

TEST_F(GridConfigTest, SeedListsNamesAndZ) {
  const GridConfig grid = load(
      "[grid]\nname = \"mine\"\nseeds = [7, 3]\n[z]\nepisodes = 4\npolicy = \"behaviour\"\n" + kDqnCell);
  EXPECT_EQ(grid.name, "mine");
  EXPECT_EQ(grid.seeds, (std::vector<std::uint64_t>{7, 3}));
  EXPECT_EQ(grid.z.episodes, 4);
  EXPECT_EQ(grid.z.policy, "behaviour");
  EXPECT_EQ(grid.runs[1].id, "dqn:acrobot->acrobot-restricted/source/seed3");
  // No [evaluation]: the preset's schedule stays (struct defaults 10000 / 10).
  EXPECT_EQ(std::get<DqnConfig>(grid.cells[0].source_config).eval_freq, 10000);
}

TEST_F(GridConfigTest, SyntaxErrorNamesTheLine) {
  expect_bad(kHeader + "[[cell]]\nalgo = \"dqn\nsource_task = 1\n", 7, {});
}

TEST_F(GridConfigTest, UnknownKeysAtEveryLevel) {
  expect_bad("[grids]\nseeds = 2\n", 1, {"unknown section [grids]", "[grid], [evaluation], [z], [task.<name>], [[cell]]"});
  expect_bad("seeds = 2\n" + kHeader + kDqnCell, 1, {"unknown key 'seeds'"});
  expect_bad("[grid]\nseeds = 2\nseed = 3\n" + kDqnCell, 3, {"unknown key 'seed' in [grid]", "name, seeds"});
  expect_bad("[grid]\nseeds = 2\n[evaluation]\neval_every = 5\n" + kDqnCell, 4,
             {"unknown key 'eval_every' in [evaluation]", "eval_freq, eval_episodes"});
  expect_bad("[grid]\nseeds = 2\n[z]\nepisode = 5\n" + kDqnCell, 4, {"unknown key 'episode' in [z]"});
  expect_bad(kHeader + kDqnCell + "budget = 5\n", 14, {"unknown key 'budget' in [[cell]]", "source_steps"});
  expect_bad(kHeader + kDqnCell + "[cell.overrides]\nlearning_rate = 0.001\nlearnig_starts = 10\n", 16,
             {"unknown dqn setting 'learnig_starts'", "learning_starts"});
  expect_bad(kHeader + kDqnCell + "[cell.target_overrides]\nnoise = 1\n", 15, {"unknown dqn setting 'noise'"});
  expect_bad(kHeader + kDqnCell + "[cell.overrides]\ntotal_timesteps = 10\n", 15,
             {"total_timesteps cannot be overridden", "source_steps and target_steps"});
}

TEST_F(GridConfigTest, WrongTypes) {
  expect_bad("[grid]\nseeds = \"ten\"\n" + kDqnCell, 2, {"seeds must be a count", "a string"});
  expect_bad("[grid]\nseeds = [1, \"2\"]\n" + kDqnCell, 2, {"seeds must be a list of integers"});
  expect_bad("[grid]\nseeds = 2\nname = 3\n" + kDqnCell, 3, {"grid.name must be a string", "an integer"});
  expect_bad("grid = 3\n" + kDqnCell, 1, {"[grid] must be a table"});
  expect_bad(kHeader + "[[cell]]\nalgo = 3\n", 7, {"algo must be a string", "an integer"});
  std::string cell = kDqnCell;
  cell.replace(cell.find("source_steps = 3000"), 19, "source_steps = \"3k\"");
  expect_bad(kHeader + cell, 11, {"source_steps must be an integer", "a string"});
  expect_bad(kHeader + kDqnCell + "[cell.overrides]\nlearning_rate = \"fast\"\n", 15,
             {"learning_rate", "must be a number"});
  expect_bad(kHeader + kDqnCell + "[cell.overrides]\nnet_arch = [64, \"x\"]\n", 15,
             {"net_arch", "list of integers"});
  expect_bad(kHeader + kDqnCell + "overrides = 5\n", 14, {"[cell.overrides] must be a table"});
  expect_bad(kHeader + "[cell]\nalgo = \"dqn\"\n", 6, {"[[cell]] sections"});
  expect_bad("[grid]\nseeds = 2\n[evaluation]\neval_freq = 1.5\n" + kDqnCell, 4,
             {"eval_freq must be an integer", "a float"});
}

TEST_F(GridConfigTest, EmptyGrids) {
  expect_bad("[grid]\nseeds = 0\n" + kDqnCell, 2, {"empty grid", "seeds = 0"});
  expect_bad("[grid]\nseeds = []\n" + kDqnCell, 2, {"empty grid", "seeds = []"});
  expect_bad(kHeader, 1, {"empty grid", "no [[cell]]"});
  expect_bad(kDqnCell, 1, {"no [grid] section"});
  expect_bad("[grid]\nname = \"x\"\n" + kDqnCell, 1, {"[grid] has no 'seeds'"});
  expect_bad("[grid]\nseeds = [1, 1]\n" + kDqnCell, 2, {"seed 1 is listed twice"});
  expect_bad("[grid]\nseeds = [-1]\n" + kDqnCell, 2, {"negative"});
}

TEST_F(GridConfigTest, TargetsNeedAKnownSourceOfTheirFamily) {
  // A target without a source: the cell's header line names the missing key.
  expect_bad(kHeader + "[[cell]]\nalgo = \"dqn\"\ntarget_task = \"acrobot-restricted\"\n", 6,
             {"[[cell]] has no 'source_task'", "a target needs its source"});
  std::string cell = kDqnCell;
  cell.replace(cell.find("\"acrobot-restricted\""), 20, "\"acrobot-shrunk\"");
  expect_bad(kHeader + cell, 9, {"unknown task 'acrobot-shrunk'", "known tasks", "acrobot-expanded"});
  cell = kDqnCell;
  cell.replace(cell.find("\"acrobot-restricted\""), 20, "\"pendulum-restricted\"");
  expect_bad(kHeader + cell, 9,
             {"target pendulum-restricted (pendulum family) cannot take a source of family acrobot"});
  cell = kDqnCell;
  cell.replace(cell.find("\"acrobot\""), 9, "\"acrobat\"");
  expect_bad(kHeader + cell, 8, {"unknown task 'acrobat'"});
  expect_bad(kHeader + "[[cell]]\nalgo = \"dqn\"\nsource_task = \"acrobot\"\n", 6, {"has no 'target_task'"});
}

TEST_F(GridConfigTest, AlgorithmsMustFitTheTask) {
  expect_bad(kHeader + "[[cell]]\nalgo = \"dqn\"\nsource_task = \"pendulum\"\ntarget_task = \"pendulum-restricted\"\n",
             7, {"algo dqn needs a discrete task", "pendulum has a continuous action space"});
  expect_bad(kHeader + "[[cell]]\nalgo = \"td3\"\nsource_task = \"acrobot\"\ntarget_task = \"acrobot-restricted\"\n",
             7, {"algo td3 needs a continuous task", "acrobot has a discrete action space"});
  expect_bad(kHeader + "[[cell]]\nalgo = \"sac\"\n", 7, {"unknown algo 'sac'", "dqn, td3, ddpg"});
  std::string cell = kDqnCell;
  cell.replace(cell.find("\"zoo\""), 5, "\"fast\"");
  expect_bad(kHeader + cell, 10, {"unknown dqn preset 'fast'", "known presets"});
}

TEST_F(GridConfigTest, MethodsMustBeKnown) {
  std::string cell = kDqnCell;
  cell.replace(cell.find("\"shaping\""), 9, "\"shapping\"");
  expect_bad(kHeader + cell, 13, {"unknown method 'shapping'", "scratch, direct, shaping, direct+shaping"});
  cell = kDqnCell;
  cell.replace(cell.find("\"shaping\""), 9, "\"scratch\"");
  expect_bad(kHeader + cell, 13, {"method 'scratch' is listed twice"});
  cell = kDqnCell;
  cell.replace(cell.find("[\"scratch\", \"shaping\"]"), 22, "[]");
  expect_bad(kHeader + cell, 13, {"lists no method"});
  cell = kDqnCell;
  cell.replace(cell.find("[\"scratch\", \"shaping\"]"), 22, "\"scratch\"");
  expect_bad(kHeader + cell, 13, {"methods must be a list of strings"});
}

TEST_F(GridConfigTest, ImpossibleBudgets) {
  std::string cell = kDqnCell;
  cell.replace(cell.find("source_steps = 3000"), 19, "source_steps = 0");
  expect_bad(kHeader + cell, 11, {"source_steps = 0 must be positive"});
  cell = kDqnCell;
  cell.replace(cell.find("target_steps = 2000"), 19, "target_steps = -5");
  expect_bad(kHeader + cell, 12, {"target_steps = -5 must be positive"});
  expect_bad("[grid]\nseeds = 2\n[evaluation]\neval_episodes = 0\n" + kDqnCell, 4,
             {"eval_episodes = 0 must be >= 1"});
  expect_bad("[grid]\nseeds = 2\n[evaluation]\neval_freq = -1\n" + kDqnCell, 4, {"eval_freq = -1 must be >= 0"});
  expect_bad("[grid]\nseeds = 2\n[z]\nepisodes = 0\n" + kDqnCell, 4, {"z.episodes = 0 must be >= 1"});
  expect_bad("[grid]\nseeds = 2\n[z]\npolicy = \"random\"\n" + kDqnCell, 4, {"z.policy 'random' is unknown"});
  expect_bad("[grid]\nseeds = 2\n[z]\npolicy = \"gaussian:0.1\"\n" + kDqnCell, 4,
             {"z.policy 'gaussian:0.1'", "actor-critic", "cell dqn:acrobot->acrobot-restricted"});
  EXPECT_EQ(load("[grid]\nseeds = 1\n[z]\npolicy = \"epsilon:0.05\"\n" + kDqnCell).z.policy, "epsilon:0.05");
  // eval_freq beyond the budget is fine: only the final evaluation happens.
  EXPECT_NO_THROW(load("[grid]\nseeds = 1\n[evaluation]\neval_freq = 1000000\n" + kDqnCell));
  // learning_starts from the overrides reaching the target budget.
  expect_bad(kHeader + kDqnCell + "[cell.overrides]\nlearning_starts = 2000\n", 15,
             {"learning_starts = 2000 (from the overrides) >= target_steps = 2000", "no update would happen"});
  expect_bad(kHeader + kDqnCell + "[cell.source_overrides]\nlearning_starts = 5000\n", 15,
             {"learning_starts = 5000", ">= source_steps = 3000", "source runs"});
  // learning_starts from the preset (paper: 50000): the target_steps line is named.
  cell = kDqnCell;
  cell.replace(cell.find("\"zoo\""), 5, "\"paper\"");
  cell.replace(cell.find("source_steps = 3000"), 19, "source_steps = 90000");
  expect_bad(kHeader + cell, 12, {"learning_starts = 50000 (from preset paper) >= target_steps = 2000"});
  // An override out of the setting's range (schema bounds).
  expect_bad(kHeader + kDqnCell + "[cell.overrides]\neval_episodes = 0\n", 15, {"eval_episodes", "must be in [1"});
}

// A grid may define its own target tasks ([task.<name>], as in a task file)
// and name them in cells; their errors name the line too.
TEST_F(GridConfigTest, UserTasksDefinedInTheGrid) {
  const std::string task = "[task.acrobot-positive]\n"  // 6
                           "env = \"acrobot\"\n"        // 7
                           "torques = [0.0, 1.0]\n";     // 8
  std::string cell = kDqnCell;
  cell.replace(cell.find("acrobot-restricted"), std::string("acrobot-restricted").size(), "acrobot-positive");
  const GridConfig grid = load(kHeader + task + cell);
  ASSERT_EQ(grid.user_tasks.size(), 1u);
  EXPECT_EQ(grid.user_tasks[0].name, "acrobot-positive");
  EXPECT_EQ(grid.user_tasks[0].action_space.torques(), (std::vector<double>{0.0, 1.0}));
  EXPECT_EQ(grid.cells[0].target_task, "acrobot-positive");
  expect_bad(kHeader + "[task.acrobot-positive]\nenv = \"pendulum\"\ntorques = [0.0, 1.0]\n" + cell, 12,
             {"target acrobot-positive (pendulum family) cannot take a source of family acrobot"});
  expect_bad(kHeader + kDqnCell.substr(0, kDqnCell.find("target_task")) + "target_task = \"acrobot-nowhere\"\n" +
                 kDqnCell.substr(kDqnCell.find("preset")),
             9, {"unknown task 'acrobot-nowhere'"});
}

TEST_F(GridConfigTest, CellNamesAreUnique) {
  expect_bad(kHeader + kDqnCell + kDqnCell, 14,
             {"cell name 'dqn:acrobot->acrobot-restricted' is already used by the cell at", "grid.toml:6"});
  expect_bad(kHeader + "[[cell]]\nname = \"a/b\"\nalgo = \"dqn\"\nsource_task = \"acrobot\"\n"
                       "target_task = \"acrobot\"\n",
             7, {"contain no '/'"});
}

TEST_F(GridConfigTest, MissingFile) {
  expect_error<std::invalid_argument>([&] { load_grid_config(file("none.toml")); },
                                      {"cannot read grid file", "none.toml"});
}

TEST(ShippedGrids, PaperQuickAndLargeParse) {
  const std::string dir = std::string(QSHAPE_DATA_DIR) + "/experiments/";
  const GridConfig paper = load_grid_config(dir + "paper.toml");
  EXPECT_EQ(paper.name, "paper");
  EXPECT_EQ(paper.seeds.size(), 5u);
  ASSERT_EQ(paper.cells.size(), 3u);
  for (const auto& cell : paper.cells) {
    EXPECT_EQ(cell.preset, "paper");
    // Phi(terminal) kept only where episodes terminate (Acrobot; Pendulum only truncates).
    std::vector<std::string> methods{"scratch", "direct", "shaping", "direct+shaping"};
    if (cell.algo == Algo::Dqn) methods.insert(methods.end(), {"shaping:keep", "direct+shaping:keep"});
    methods.push_back("direct:carry");
    EXPECT_EQ(cell.methods, methods);
    EXPECT_EQ(cell.z_policy, cell.algo == Algo::Dqn ? "epsilon:0.05" : "greedy");
  }
  EXPECT_EQ(paper.cells[0].algo, Algo::Dqn);
  EXPECT_EQ(paper.cells[0].target_task, "acrobot-restricted");
  EXPECT_EQ(paper.cells[0].source_steps, 200000);
  EXPECT_EQ(paper.cells[0].target_steps, 100000);
  EXPECT_EQ(std::get<DqnConfig>(paper.cells[0].target_config).learning_starts, 50000);
  EXPECT_EQ(paper.cells[1].algo, Algo::Td3);
  EXPECT_EQ(paper.cells[2].algo, Algo::Ddpg);
  for (std::size_t c : {1u, 2u}) {
    EXPECT_EQ(paper.cells[c].source_task, "pendulum");
    EXPECT_EQ(paper.cells[c].target_task, "pendulum-restricted");
    EXPECT_EQ(paper.cells[c].source_steps, 100000);
    EXPECT_EQ(paper.cells[c].target_steps, 50000);
  }
  EXPECT_EQ(std::get<ActorCriticConfig>(paper.cells[2].source_config).num_critics(), 1u);
  EXPECT_EQ(paper.runs.size(), 5u * (1u + 7u) + 2u * 5u * (1u + 5u));

  const GridConfig quick = load_grid_config(dir + "quick.toml");
  EXPECT_GE(quick.seeds.size(), 5u);
  EXPECT_EQ(quick.cells.size(), 2u);

  const GridConfig large = load_grid_config(dir + "large.toml");
  EXPECT_GE(large.seeds.size(), 100u);
}

}  // namespace
}  // namespace qshape
