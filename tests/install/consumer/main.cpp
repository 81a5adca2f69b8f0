// Steps an Acrobot batch, reads a DQN preset and builds its Q-network, all
// through qshape::qshape; prints one line for the test to check.
#include <cstdint>
#include <cstdio>
#include <vector>

#include "qshape/agents/dqn.hpp"
#include "qshape/kernels/build_info.hpp"
#include "qshape/envs/acrobot.hpp"
#include "qshape/envs/task.hpp"

#if __has_include(<hdf5.h>)
#error "qshape::qshape must not put HDF5 on the include path"
#endif

int main() {
  const qshape::Task task = qshape::task_by_name("acrobot");
  qshape::AcrobotBatch<float> batch(8, 0, {}, task.action_space);
  const std::vector<std::int32_t> actions(8, 2);
  for (int t = 0; t < 10; ++t) batch.step(actions.data());
  const qshape::DqnConfig config = qshape::dqn_preset("zoo");  // from $QSHAPE_DATA_DIR
  std::printf("qshape %s: 8 acrobots stepped, obs[0] = %.3f, zoo preset net_arch[0] = %lld\n",
              qshape::build_info().version.c_str(), static_cast<double>(batch.out.obs[0]),
              static_cast<long long>(config.net_arch.at(0)));
  return 0;
}
