// The processes `qshape experiment` runs as: the ranks of an MPI launch
// (mpiexec -n N qshape experiment ...), or this process alone (no launcher,
// or a build without MPI: QSHAPE_MPI=OFF). Only the calling (main) thread
// talks to MPI; the grid's worker threads never do.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace qshape::cli {

// True if an MPI launcher (mpiexec/Hydra, Open MPI's, a PMI or PMIx one such
// as srun) started this process, by its environment variables: only then is
// MPI initialised, so that a single-process run needs no /dev/shm.
bool launched_by_mpi();
// Outside an MPI launch, gives SIGHUP, SIGSEGV, SIGBUS, SIGILL and SIGFPE
// their default actions back from the handlers the MPI transport's library
// (UCX) installs as it loads: SIGHUP then ends the process (exit status 129).
void restore_default_signals();

class MpiWorld {
 public:
  // MPI_Init_thread (funneled) if built with MPI and started by an MPI
  // launcher (its environment variables); otherwise a world of this process alone.
  MpiWorld();
  ~MpiWorld();  // MPI_Finalize
  MpiWorld(const MpiWorld&) = delete;
  MpiWorld& operator=(const MpiWorld&) = delete;

  // Throws if a launcher started several copies of this process but MPI
  // sees each alone (a launcher of another MPI, or a build without MPI).
  void check_launcher() const;

  // True if MPI was initialised (an MPI launch).
  bool initialised() const;
  int rank() const { return rank_; }
  int size() const { return size_; }

  // Every rank gets the sum over the ranks.
  double sum(double value) const;
  // Every rank gets, entry by entry, the maximum over the ranks (all the
  // same length).
  void max_each(std::vector<std::uint8_t>& values) const;
  // Every rank gets each rank's `text` (each at most 255 bytes), by rank.
  std::vector<std::string> gather_all(const std::string& text) const;
  // Every rank gets each rank's `values` (any length), one after the other by rank.
  std::vector<double> gather_all(const std::vector<double>& values) const;
  // This machine's name, as MPI reports it (the host name without MPI).
  std::string processor_name() const;
  // Ends every rank at once with exit code `code` (one rank's error would
  // otherwise leave the others waiting at the next collective forever).
  [[noreturn]] void abort(int code) const;

 private:
  int rank_ = 0;
  int size_ = 1;
  bool initialised_ = false;
};

}  // namespace qshape::cli
