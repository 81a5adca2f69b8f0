// libFuzzer target: the results-file readers (the report, and the check a
// finished grid makes before it runs again) on arbitrary bytes (tools/fuzz.sh).
#include "fuzz_input.hpp"
#include "qshape/experiment/experiment_checkpoint.hpp"
#include "qshape/experiment/experiment_config.hpp"
#include "qshape/experiment/report.hpp"

namespace {

// The grid of the seed results file (tests/fuzz/corpus/results_file/).
const char* kGrid = R"([grid]
name = "small"
seeds = 1

[evaluation]
eval_freq = 400
eval_episodes = 1

[z]
episodes = 1

[[cell]]
algo = "dqn"
source_task = "acrobot"
target_task = "acrobot-restricted"
preset = "zoo"
source_steps = 600
target_steps = 400
methods = ["scratch", "shaping"]
[cell.overrides]
net_arch = [4]
learning_starts = 200
buffer_size = 600
)";

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace qshape;
  static const GridConfig grid = parse_grid_config(kGrid, "grid.toml");
  const std::string path = fuzz::file_of(data, size);
  ReportOptions options;
  options.resamples = 20;
  fuzz::refuse_or_read([&] { compute_report(path, options); });
  fuzz::refuse_or_read([&] { results_are_finished(path, grid); });
  return 0;
}
