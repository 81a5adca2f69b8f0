#include "mpi_world.hpp"

#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <stdexcept>
#include <string>

#include <unistd.h>

#if QSHAPE_MPI
#include <mpi.h>
#endif

namespace qshape::cli {

namespace {

constexpr std::size_t kTextBytes = 256;  // gather_all's fixed slot per rank

#if QSHAPE_MPI
void check(int status, const char* call) {
  if (status != MPI_SUCCESS) throw std::runtime_error(std::string("MPI: ") + call + " failed");
}
#endif

}  // namespace

bool launched_by_mpi() {
  for (const char* variable : {"PMI_RANK", "PMI_SIZE", "PMI_FD", "PMIX_RANK", "OMPI_COMM_WORLD_SIZE",
                               "HYDRA_CONTROL_FD", "MPI_LOCALNRANKS"})
    if (std::getenv(variable) != nullptr) return true;
  return false;
}

void restore_default_signals() {
  if (launched_by_mpi()) return;
  // UCX (under MPICH) catches these as its library loads, SIGHUP to print
  // debug information: a single process keeps no MPI, so none of that.
  for (const int signal : {SIGHUP, SIGSEGV, SIGBUS, SIGILL, SIGFPE}) std::signal(signal, SIG_DFL);
}

MpiWorld::MpiWorld() {
#if QSHAPE_MPI
  if (!launched_by_mpi()) return;
  int provided = 0;
  check(MPI_Init_thread(nullptr, nullptr, MPI_THREAD_FUNNELED, &provided), "MPI_Init_thread");
  initialised_ = true;
  check(MPI_Comm_rank(MPI_COMM_WORLD, &rank_), "MPI_Comm_rank");
  check(MPI_Comm_size(MPI_COMM_WORLD, &size_), "MPI_Comm_size");
#endif
}

bool MpiWorld::initialised() const { return initialised_; }

void MpiWorld::check_launcher() const {
  // A launcher this build cannot talk to (another MPI's mpiexec, srun
  // without a matching PMI, any launcher of a build without MPI) starts R
  // copies that each see a world of one: every copy would run the whole grid
  // into the same files. The launchers' own variables give that away.
  if (size_ > 1) return;
  for (const char* variable : {"PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "SLURM_STEP_NUM_TASKS"}) {
    const char* value = std::getenv(variable);
    if (value != nullptr && std::atoi(value) > 1)
      throw std::runtime_error(std::string("launched as one of ") + value + " processes (" + variable + "=" + value +
                               ") but this process's MPI world has one rank: " +
                               (QSHAPE_MPI ? "this qshape's MPI (MPICH) is not the launcher's; launch it with "
                                             "MPICH's mpiexec"
                                           : "this qshape was built without MPI (QSHAPE_MPI=OFF)"));
  }
}

MpiWorld::~MpiWorld() {
#if QSHAPE_MPI
  if (initialised_) MPI_Finalize();
#endif
}

double MpiWorld::sum(double value) const {
#if QSHAPE_MPI
  if (!initialised_) return value;
  double total = 0;
  check(MPI_Allreduce(&value, &total, 1, MPI_DOUBLE, MPI_SUM, MPI_COMM_WORLD), "MPI_Allreduce");
  return total;
#else
  return value;
#endif
}

void MpiWorld::max_each(std::vector<std::uint8_t>& values) const {
#if QSHAPE_MPI
  if (!initialised_) return;
  check(MPI_Allreduce(MPI_IN_PLACE, values.data(), static_cast<int>(values.size()), MPI_UINT8_T, MPI_MAX,
                      MPI_COMM_WORLD),
        "MPI_Allreduce");
#else
  (void)values;
#endif
}

std::vector<std::string> MpiWorld::gather_all(const std::string& text) const {
  if (text.size() >= kTextBytes)
    throw std::invalid_argument("MpiWorld::gather_all: '" + text + "' is longer than " +
                                std::to_string(kTextBytes - 1) + " bytes");
  std::vector<char> mine(kTextBytes, '\0');
  std::copy(text.begin(), text.end(), mine.begin());
  std::vector<char> all(kTextBytes * static_cast<std::size_t>(size_), '\0');
#if QSHAPE_MPI
  if (initialised_)
    check(MPI_Allgather(mine.data(), static_cast<int>(kTextBytes), MPI_CHAR, all.data(),
                        static_cast<int>(kTextBytes), MPI_CHAR, MPI_COMM_WORLD),
          "MPI_Allgather");
  else
    all = mine;
#else
  all = mine;
#endif
  std::vector<std::string> texts;
  for (int r = 0; r < size_; ++r) texts.emplace_back(all.data() + kTextBytes * static_cast<std::size_t>(r));
  return texts;
}

std::vector<double> MpiWorld::gather_all(const std::vector<double>& values) const {
#if QSHAPE_MPI
  if (!initialised_) return values;
  const int mine = static_cast<int>(values.size());
  std::vector<int> counts(static_cast<std::size_t>(size_)), offsets(static_cast<std::size_t>(size_));
  check(MPI_Allgather(&mine, 1, MPI_INT, counts.data(), 1, MPI_INT, MPI_COMM_WORLD), "MPI_Allgather");
  int total = 0;
  for (std::size_t r = 0; r < counts.size(); ++r) {
    offsets[r] = total;
    total += counts[r];
  }
  std::vector<double> all(static_cast<std::size_t>(total));
  check(MPI_Allgatherv(values.data(), mine, MPI_DOUBLE, all.data(), counts.data(), offsets.data(), MPI_DOUBLE,
                       MPI_COMM_WORLD),
        "MPI_Allgatherv");
  return all;
#else
  return values;
#endif
}

std::string MpiWorld::processor_name() const {
#if QSHAPE_MPI
  if (initialised_) {
    char name[MPI_MAX_PROCESSOR_NAME] = {};
    int length = 0;
    check(MPI_Get_processor_name(name, &length), "MPI_Get_processor_name");
    return std::string(name, static_cast<std::size_t>(length));
  }
#endif
  char name[256] = {};
  gethostname(name, sizeof name - 1);
  return name;
}

void MpiWorld::abort(int code) const {
#if QSHAPE_MPI
  if (initialised_ && size_ > 1) MPI_Abort(MPI_COMM_WORLD, code);
#endif
  std::exit(code);
}

}  // namespace qshape::cli
