// The extension _qshape: qshape.make_vec and the batch it returns
// (docs/python.md), and the module definition.
//
// A batch wraps a PendulumBatch or AcrobotBatch of the library as it is:
// step() calls the C++ step once (OpenMP over `threads`, the GIL released)
// and returns its columns in Gymnasium's (num_envs, ...) layout. With
// copy=True they are copies: the observation columns are feature-major
// (obs[k * n + i]), so the (num_envs, obs_dim) row-major observation is a
// transposing copy. With copy=False they are read-only views of the columns
// themselves (the observation a strided one), made once and returned by
// every call; their base holds the C++ batch, so they stay valid memory
// after the VecEnv is gone. obs_feature_major is the column itself.
#include <omp.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <limits>
#include <memory>
#include <mutex>
#include <type_traits>
#include <utility>

#include "bindings.hpp"
#include "qshape/kernels/build_info.hpp"
#include "qshape/envs/acrobot.hpp"
#include "qshape/envs/pendulum.hpp"
#include "qshape/io/task_file.hpp"

namespace qshape::python {

std::string shape_text(const py::array& array) {
  std::string text = "(";
  for (py::ssize_t k = 0; k < array.ndim(); ++k) text += (k ? ", " : "") + std::to_string(array.shape(k));
  return text + (array.ndim() == 1 ? ",)" : ")");
}

void require_file(const std::string& path, const std::string& what) {
  std::error_code ignored;
  if (!std::filesystem::is_regular_file(path, ignored)) {
    PyErr_SetString(PyExc_FileNotFoundError, (what + " '" + path + "' is not a file").c_str());
    throw py::error_already_set();
  }
}

namespace {

std::string fspath(const py::handle& path) {
  return py::str(py::module_::import("os").attr("fspath")(path)).cast<std::string>();
}

}  // namespace

Task resolve_task(const std::string& name, const py::object& tasks) {
  std::vector<std::string> files;
  if (!tasks.is_none()) {
    if (py::isinstance<py::str>(tasks) || py::hasattr(tasks, "__fspath__"))
      files.push_back(fspath(tasks));
    else
      for (const py::handle item : tasks) files.push_back(fspath(item));
  }
  for (const std::string& file : files) require_file(file, "task file");
  return find_task(name, read_task_files(files));
}

namespace {

// The OpenMP thread count of the calling thread, for one scope.
class OmpThreads {
 public:
  explicit OmpThreads(int threads) : saved_(omp_get_max_threads()) { omp_set_num_threads(threads); }
  ~OmpThreads() { omp_set_num_threads(saved_); }
  OmpThreads(const OmpThreads&) = delete;
  OmpThreads& operator=(const OmpThreads&) = delete;

 private:
  int saved_;
};

template <class Real>
const char* dtype_name() {
  return std::is_same_v<Real, float> ? "float32" : "float64";
}

std::string dtype_text(const py::array& array) { return py::str(array.dtype()).cast<std::string>(); }

// Env-family glue: how to build a batch for a task, its bounds and state.
template <class Real>
struct PendulumFamily {
  using Batch = PendulumBatch<Real>;
  using Action = Real;
  static constexpr std::size_t kObsDim = PendulumSpec::kObsDim;
  static constexpr std::size_t kStateDim = PendulumSpec::kStateDim;
  static constexpr const char* kStateNames = "th, thdot";
  static Batch make(const Task& task, std::size_t n, std::uint64_t seed) {
    return Batch(n, seed, PendulumParams{}, task.action_space);
  }
  static int time_limit(const Batch& b) { return b.params().time_limit; }
  static std::vector<double> obs_high(const Batch& b) { return {1.0, 1.0, b.params().max_speed}; }
  static void set_state(Batch& b, std::size_t i, const double* s) { b.set_state(i, s[0], s[1]); }
  static double state(const Batch& b, std::size_t k, std::size_t i) { return k == 0 ? b.th[i] : b.thdot[i]; }
};

// A torque table on the pendulum: action indices, as the C++ learners step it (envs/env_batch.hpp).
template <class Real>
struct PendulumTableFamily : PendulumFamily<Real> {
  using Batch = PendulumTableBatch<Real>;
  using Action = std::int32_t;
  static Batch make(const Task& task, std::size_t n, std::uint64_t seed) { return Batch(n, seed, task.action_space); }
};

template <class Real>
struct AcrobotFamily {
  using Batch = AcrobotBatch<Real>;
  using Action = std::int32_t;
  static constexpr std::size_t kObsDim = AcrobotSpec::kObsDim;
  static constexpr std::size_t kStateDim = AcrobotSpec::kStateDim;
  static constexpr const char* kStateNames = "theta1, theta2, dtheta1, dtheta2";
  static Batch make(const Task& task, std::size_t n, std::uint64_t seed) {
    return Batch(n, seed, AcrobotParams{}, task.action_space);
  }
  static int time_limit(const Batch& b) { return b.params().time_limit; }
  static std::vector<double> obs_high(const Batch& b) {
    return {1.0, 1.0, 1.0, 1.0, b.params().max_vel_1, b.params().max_vel_2};
  }
  static void set_state(Batch& b, std::size_t i, const double* s) { b.set_state(i, s[0], s[1], s[2], s[3]); }
  static double state(const Batch& b, std::size_t k, std::size_t i) {
    const Real* columns[] = {b.theta1.data(), b.theta2.data(), b.dtheta1.data(), b.dtheta2.data()};
    return columns[k][i];
  }
};

// The batch as Python sees it; VecEnvOf<Family> is the one implementation.
class VecEnv {
 public:
  VecEnv(Task task, std::size_t n, std::uint64_t seed, int threads, bool copy)
      : task_(std::move(task)), n_(n), seed_(seed), threads_(threads), copy_(copy) {}
  virtual ~VecEnv() = default;
  VecEnv(const VecEnv&) = delete;
  VecEnv& operator=(const VecEnv&) = delete;

  virtual py::array reset() = 0;
  virtual py::tuple step(const py::handle& actions) = 0;
  virtual py::array obs_feature_major() const = 0;
  virtual py::array state() = 0;
  virtual void set_state(std::int64_t i, const py::handle& state) = 0;
  virtual py::dict observation_space() const = 0;
  virtual const char* precision() const = 0;
  virtual std::size_t obs_dim() const = 0;
  virtual int time_limit() const = 0;

  py::dict action_space() const {
    const ActionSpace& space = task_.action_space;
    py::dict d;
    if (space.is_discrete()) {
      d["type"] = "Discrete";
      d["n"] = space.num_actions();
      d["start"] = 0;
      d["dtype"] = "int64";
      d["torques"] = py::cast(space.torques());
      return d;
    }
    py::list intervals;
    for (const TorqueInterval& interval : space.intervals()) intervals.append(py::make_tuple(interval.low, interval.high));
    d["type"] = "Box";
    d["low"] = py::make_tuple(space.low());
    d["high"] = py::make_tuple(space.high());
    d["shape"] = py::make_tuple(1);
    d["dtype"] = precision_dtype();
    d["intervals"] = intervals;
    d["action_map"] = action_map_name(task_.action_map);
    return d;
  }

  const Task& task() const { return task_; }
  std::size_t num_envs() const { return n_; }
  std::uint64_t seed() const { return seed_; }
  int threads() const { return threads_; }
  bool copy() const { return copy_; }
  void set_threads(int threads) {
    if (threads < 1) throw py::value_error("threads must be >= 1, got " + std::to_string(threads));
    threads_ = threads;
  }
  std::string repr() const {
    return "qshape.VecEnv(task='" + task_.name + "', num_envs=" + std::to_string(n_) + ", seed=" +
           std::to_string(seed_) + ", precision='" + precision() + "', threads=" + std::to_string(threads_) +
           ", copy=" + (copy_ ? "True" : "False") + ")";
  }

 protected:
  virtual const char* precision_dtype() const = 0;

  Task task_;
  std::size_t n_;
  std::uint64_t seed_;
  int threads_;
  bool copy_;
};

// A read-only numpy array over `data`, without a copy; `owner` is its base.
py::array read_only_view(const py::dtype& dtype, std::vector<py::ssize_t> shape, std::vector<py::ssize_t> strides,
                         const void* data, const py::handle& owner) {
  py::array view(dtype, std::move(shape), std::move(strides), data, owner);
  view.attr("flags").attr("writeable") = false;
  return view;
}

template <class Family>
class VecEnvOf final : public VecEnv {
  using Batch = typename Family::Batch;
  using Real = typename Batch::Scalar;
  using Action = typename Family::Action;
  static constexpr std::size_t kObsDim = Family::kObsDim;
  static constexpr std::size_t kStateDim = Family::kStateDim;
  static constexpr bool kDiscrete = std::is_same_v<Action, std::int32_t>;

 public:
  VecEnvOf(Task task, std::size_t n, std::uint64_t seed, int threads, bool copy)
      : VecEnv(std::move(task), n, seed, threads, copy),
        batch_(std::make_shared<Batch>(Family::make(task_, n, seed))),
        owner_(new std::shared_ptr<Batch>(batch_),
               [](void* owner) { delete static_cast<std::shared_ptr<Batch>*>(owner); }) {
    if constexpr (kDiscrete) indices_.resize(n);
    if (!copy) {
      const auto& out = batch_->out;
      const auto n_size = static_cast<py::ssize_t>(n);
      constexpr auto real = static_cast<py::ssize_t>(sizeof(Real));
      views_.obs = read_only_view(py::dtype::of<Real>(), {n_size, static_cast<py::ssize_t>(kObsDim)},
                                  {real, n_size * real}, out.obs.data(), owner_);
      views_.reward = read_only_view(py::dtype::of<Real>(), {n_size}, {real}, out.reward.data(), owner_);
      // The flag columns hold the bytes 0 and 1, numpy's bool representation.
      static_assert(sizeof(bool) == sizeof(out.terminated[0]));
      views_.terminated = read_only_view(py::dtype::of<bool>(), {n_size}, {1}, out.terminated.data(), owner_);
      views_.truncated = read_only_view(py::dtype::of<bool>(), {n_size}, {1}, out.truncated.data(), owner_);
    }
  }

  // The first reset() returns the start states the batch drew when it was
  // built (those a C++ batch of this seed starts from); each later one draws
  // new ones, continuing every env's random stream.
  py::array reset() override {
    std::unique_lock<std::mutex> lock = lock_batch();
    py::array obs = copy_ ? py::array_t<Real>({n_, kObsDim}) : py::reinterpret_borrow<py::array>(views_.obs);
    Real* const dst = copy_ ? static_cast<Real*>(obs.mutable_data()) : nullptr;
    {
      py::gil_scoped_release release;
      if (reset_called_) batch_->reset();
      if (copy_) copy_obs(batch_->out.obs.data(), dst);
    }
    reset_called_ = true;
    return obs;
  }

  py::tuple step(const py::handle& actions) override {
    std::unique_lock<std::mutex> lock = lock_batch();
    require_reset("step()");
    py::object kept;  // the converted actions, alive until the step is done
    const Action* a = convert_actions(actions, kept);
    if (!copy_) {
      bool finished = false;
      {
        py::gil_scoped_release release;
        finished = step_batch(a);
      }
      return py::make_tuple(views_.obs, views_.reward, views_.terminated, views_.truncated, step_info(finished));
    }
    py::array_t<Real> obs({n_, kObsDim});
    py::array_t<Real> reward(n_);
    py::array_t<bool> terminated(n_), truncated(n_);
    Real* const obs_out = obs.mutable_data();
    Real* const reward_out = reward.mutable_data();
    bool* const terminated_out = terminated.mutable_data();
    bool* const truncated_out = truncated.mutable_data();
    bool finished = false;
    {
      py::gil_scoped_release release;
      finished = step_batch(a);
      const auto& out = batch_->out;
      copy_obs(out.obs.data(), obs_out);
      std::memcpy(reward_out, out.reward.data(), n_ * sizeof(Real));
      std::memcpy(terminated_out, out.terminated.data(), n_);  // bytes 0 and 1, as bool
      std::memcpy(truncated_out, out.truncated.data(), n_);
    }
    return py::make_tuple(obs, reward, terminated, truncated, step_info(finished));
  }

  py::array obs_feature_major() const override {
    const auto n = static_cast<py::ssize_t>(n_);
    constexpr auto real = static_cast<py::ssize_t>(sizeof(Real));
    return read_only_view(py::dtype::of<Real>(), {static_cast<py::ssize_t>(kObsDim), n}, {n * real, real},
                          batch_->out.obs.data(), owner_);
  }

  py::array state() override {
    std::unique_lock<std::mutex> lock = lock_batch();
    py::array_t<double> s({n_, kStateDim});
    double* const dst = s.mutable_data();
    for (std::size_t i = 0; i < n_; ++i)
      for (std::size_t k = 0; k < kStateDim; ++k) dst[i * kStateDim + k] = Family::state(*batch_, k, i);
    return s;
  }

  void set_state(std::int64_t i, const py::handle& state) override {
    std::unique_lock<std::mutex> lock = lock_batch();
    require_reset("set_state()");
    if (i < 0 || static_cast<std::uint64_t>(i) >= n_)
      throw py::index_error("env " + std::to_string(i) + " is not in a batch of " + std::to_string(n_));
    py::array given = py::array::ensure(state);
    const char kind = given ? given.dtype().kind() : 'O';
    if (kind != 'f' && kind != 'i' && kind != 'u')
      throw py::value_error(task_.family_name() + " state must be " + std::to_string(kStateDim) +
                            " numbers (" + Family::kStateNames + ")");
    if (given.ndim() != 1 || static_cast<std::size_t>(given.shape(0)) != kStateDim)
      throw py::value_error(task_.family_name() + " state must have shape (" + std::to_string(kStateDim) + ",) (" +
                            Family::kStateNames + "), got " + shape_text(given));
    const auto values = py::array_t<double, py::array::c_style | py::array::forcecast>::ensure(given);
    for (std::size_t k = 0; k < kStateDim; ++k)
      if (!std::isfinite(values.data()[k]))
        throw py::value_error(task_.family_name() + " state values must be finite, got " +
                              py::repr(given).cast<std::string>());
    Family::set_state(*batch_, static_cast<std::size_t>(i), values.data());
  }

  py::dict observation_space() const override {
    py::list low, high;
    for (const double h : Family::obs_high(*batch_)) {
      high.append(static_cast<double>(static_cast<Real>(h)));
      low.append(-static_cast<double>(static_cast<Real>(h)));
    }
    py::dict d;
    d["type"] = "Box";
    d["low"] = py::tuple(low);
    d["high"] = py::tuple(high);
    d["shape"] = py::make_tuple(kObsDim);
    d["dtype"] = dtype_name<Real>();
    return d;
  }

  const char* precision() const override { return std::is_same_v<Real, float> ? "float" : "double"; }
  std::size_t obs_dim() const override { return kObsDim; }
  int time_limit() const override { return Family::time_limit(*batch_); }

 protected:
  const char* precision_dtype() const override { return dtype_name<Real>(); }

 private:
  // Waits for the batch without holding the GIL: another thread may be
  // stepping it with the GIL released.
  std::unique_lock<std::mutex> lock_batch() {
    std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
    if (!lock.owns_lock()) {
      py::gil_scoped_release release;
      lock.lock();
    }
    return lock;
  }

  void require_reset(const char* what) const {
    if (!reset_called_) throw std::runtime_error(std::string("call reset() before ") + what);
  }

  // The C++ step, called without the GIL; true if an episode ended in it.
  bool step_batch(const Action* a) {
    {
      const OmpThreads omp_threads(threads_);
      batch_->step(a);
    }
    const std::uint8_t* terminated = batch_->out.terminated.data();
    const std::uint8_t* truncated = batch_->out.truncated.data();
    std::uint8_t any = 0;
    for (std::size_t i = 0; i < n_; ++i) any |= terminated[i] | truncated[i];
    return any != 0;
  }

  py::dict step_info(bool finished) const {
    py::dict info;
    if (finished) add_final_info(info);
    return info;
  }

  // (n, obs_dim) row-major from the feature-major column.
  void copy_obs(const Real* src, Real* dst) const {
    for (std::size_t i = 0; i < n_; ++i)
      for (std::size_t k = 0; k < kObsDim; ++k) dst[i * kObsDim + k] = src[k * n_ + i];
  }

  // Gymnasium 1.x same-step autoreset keys, for envs whose episode ended in
  // this step (the step's obs already holds their new episode's first one):
  // final_obs (NaN rows elsewhere) and final_info with their masks, and
  // episode = {r: return, l: length} (0 elsewhere) with its mask, as
  // Gymnasium's RecordEpisodeStatistics has them.
  void add_final_info(py::dict& info) const {
    const auto& out = batch_->out;
    py::array_t<Real> final_obs({n_, kObsDim});
    py::array_t<bool> mask(n_), info_mask(n_), episode_mask(n_);
    py::array_t<Real> episode_return(n_);
    py::array_t<std::int64_t> episode_length(n_);
    Real* const fo = final_obs.mutable_data();
    bool* const m = mask.mutable_data();
    Real* const r = episode_return.mutable_data();
    std::int64_t* const l = episode_length.mutable_data();
    const std::size_t n = n_;  // locals, so that the loops vectorise
    const std::uint8_t* terminated = out.terminated.data();
    const std::uint8_t* truncated = out.truncated.data();
    const Real* final_return = out.final_return.data();
    const std::int32_t* final_length = out.final_length.data();
    const Real* src = out.final_obs.data();
    for (std::size_t i = 0; i < n; ++i) {
      m[i] = (terminated[i] | truncated[i]) != 0;
      r[i] = m[i] ? final_return[i] : Real(0);
      l[i] = m[i] ? final_length[i] : 0;
    }
    const Real nan = std::numeric_limits<Real>::quiet_NaN();
    for (std::size_t i = 0; i < n; ++i)
      for (std::size_t k = 0; k < kObsDim; ++k) fo[i * kObsDim + k] = m[i] ? src[k * n + i] : nan;
    std::memcpy(info_mask.mutable_data(), m, n_);
    std::memcpy(episode_mask.mutable_data(), m, n_);
    info["final_obs"] = final_obs;
    info["_final_obs"] = mask;
    info["final_info"] = py::dict();
    info["_final_info"] = info_mask;
    py::dict episode;
    episode["r"] = episode_return;
    episode["l"] = episode_length;
    info["episode"] = episode;
    info["_episode"] = episode_mask;
  }

  const Action* convert_actions(const py::handle& actions, py::object& kept) {
    py::array given = py::isinstance<py::array>(actions) ? py::reinterpret_borrow<py::array>(actions)
                                                          : py::array::ensure(actions);
    if (!given)
      throw py::value_error("actions of task '" + task_.name + "' must be a numpy array, got " +
                            py::repr(py::type::handle_of(actions)).cast<std::string>());
    const char kind = given.dtype().kind();
    if constexpr (kDiscrete) {
      if (kind != 'i' && kind != 'u')
        throw py::value_error("task '" + task_.name + "' has discrete actions " + task_.action_space.describe() +
                              ": pass integer action indices (int64), got dtype " + dtype_text(given));
      if (given.ndim() != 1 || static_cast<std::size_t>(given.shape(0)) != n_)
        throw py::value_error("actions must have shape (" + std::to_string(n_) +
                              ",), one action index per env, got " + shape_text(given));
      if (kind == 'u')
        copy_indices<std::uint64_t>(given);
      else
        copy_indices<std::int64_t>(given);
      return indices_.data();
    } else {
      if (kind != 'f')
        throw py::value_error("task '" + task_.name + "' has continuous actions " + task_.action_space.describe() +
                              ": pass float torques (" + dtype_name<Real>() + "), got dtype " + dtype_text(given));
      const bool column = given.ndim() == 2 && given.shape(1) == 1;
      if (!(given.ndim() == 1 || column) || static_cast<std::size_t>(given.shape(0)) != n_)
        throw py::value_error("actions must have shape (" + std::to_string(n_) + ",) or (" + std::to_string(n_) +
                              ", 1), one torque per env, got " + shape_text(given));
      if (py::isinstance<py::array_t<Real, py::array::c_style>>(given)) {  // the batch's layout: used in place
        const auto* t = static_cast<const Action*>(given.data());
        kept = std::move(given);
        return t;
      }
      const bool converts = !py::isinstance<py::array_t<Real>>(given);
      auto torques = py::array_t<Real, py::array::c_style | py::array::forcecast>::ensure(given);
      const Real* t = torques.data();
      if (converts)  // a value may not survive the conversion; the batch checks the others
        for (std::size_t i = 0; i < n_; ++i)
          if (!std::isfinite(t[i])) {
            const py::object value = given.attr("reshape")(-1)[py::int_(i)];
            const bool overflows = py::module_::import("math").attr("isfinite")(value).cast<bool>();
            throw py::value_error("torque of env " + std::to_string(i) + " is " + py::str(value).cast<std::string>() +
                                  (overflows ? std::string(", not finite as ") + dtype_name<Real>() : std::string()) +
                                  ": actions must be finite torques");
          }
      kept = torques;
      return t;
    }
  }

  // Narrows every index, then names the first one outside the action space, if any.
  template <class Index>
  void copy_indices(const py::array& given) {
    const auto values = py::array_t<Index, py::array::c_style | py::array::forcecast>::ensure(given);
    const Index* v = values.data();
    const auto count = static_cast<Index>(task_.action_space.num_actions());
    const auto outside = [count](Index x) {
      if constexpr (std::is_signed_v<Index>)
        return x < 0 || x >= count;
      else
        return x >= count;
    };
    std::int32_t* const narrowed = indices_.data();
    Index low = 0, high = 0;  // min and max, without an early exit, so that the pass vectorises
    for (std::size_t i = 0; i < n_; ++i) {
      low = std::min(low, v[i]);
      high = std::max(high, v[i]);
      narrowed[i] = static_cast<std::int32_t>(v[i]);
    }
    if (!outside(low) && !outside(high)) return;
    std::size_t i = 0;
    while (!outside(v[i])) ++i;
    throw py::value_error("action " + std::to_string(v[i]) + " of env " + std::to_string(i) +
                          " is not in the action space " + task_.action_space.describe() + " of task '" + task_.name +
                          "' (valid indices 0.." + std::to_string(count - 1) + ")");
  }

  // The step's outputs as views, when copy is false.
  struct Views {
    py::object obs, reward, terminated, truncated;
  };

  std::shared_ptr<Batch> batch_;
  py::capsule owner_;  // holds batch_: the base of every view
  Views views_;
  std::mutex mutex_;
  bool reset_called_ = false;
  std::vector<std::int32_t> indices_;  // [n] discrete actions, narrowed
};

}  // namespace

std::uint64_t seed_value(const py::handle& seed) {
  const py::object index = py::reinterpret_steal<py::object>(PyNumber_Index(seed.ptr()));
  if (!index) {
    PyErr_Clear();
    throw py::value_error("seed must be an integer, got " + py::repr(seed).cast<std::string>());
  }
  const unsigned long long value = PyLong_AsUnsignedLongLong(index.ptr());
  if (PyErr_Occurred()) {
    PyErr_Clear();
    throw py::value_error("seed must be in [0, 2**64), got " + py::repr(seed).cast<std::string>());
  }
  return value;
}

namespace {

std::unique_ptr<VecEnv> make_vec(const std::string& task_name, std::int64_t num_envs, const py::object& seed,
                                 const std::string& precision, int threads, const py::object& tasks, bool copy) {
  if (num_envs < 1) throw py::value_error("num_envs must be >= 1, got " + std::to_string(num_envs));
  if (threads < 1) throw py::value_error("threads must be >= 1, got " + std::to_string(threads));
  if (precision != "float" && precision != "double")
    throw py::value_error("precision must be 'float' (the fast kernels) or 'double' (the Gymnasium-exact ones), got '" +
                          precision + "'");
  const std::uint64_t s = seed_value(seed);
  Task task = resolve_task(task_name, tasks);
  const auto n = static_cast<std::size_t>(num_envs);
  const bool single = precision == "float";
  if (task.family == EnvFamily::Pendulum) {
    if (task.action_space.is_discrete()) {
      if (single) return std::make_unique<VecEnvOf<PendulumTableFamily<float>>>(std::move(task), n, s, threads, copy);
      return std::make_unique<VecEnvOf<PendulumTableFamily<double>>>(std::move(task), n, s, threads, copy);
    }
    if (single) return std::make_unique<VecEnvOf<PendulumFamily<float>>>(std::move(task), n, s, threads, copy);
    return std::make_unique<VecEnvOf<PendulumFamily<double>>>(std::move(task), n, s, threads, copy);
  }
  if (single) return std::make_unique<VecEnvOf<AcrobotFamily<float>>>(std::move(task), n, s, threads, copy);
  return std::make_unique<VecEnvOf<AcrobotFamily<double>>>(std::move(task), n, s, threads, copy);
}

}  // namespace

}  // namespace qshape::python

PYBIND11_MODULE(_qshape, m) {
  namespace py = pybind11;
  using namespace qshape::python;
  m.doc() = "qshape's environment batches and shaping potentials (docs/python.md)";
  m.attr("__version__") = qshape::build_info().version;
  py::dict build;
  for (const auto& [name, value] : qshape::build_info_fields()) build[py::str(name)] = value;
  m.attr("build_info") = build;

  py::class_<VecEnv>(m, "VecEnv",
                     "A batch of environments of one task, stepped together in C++ (same-step autoreset, as "
                     "Gymnasium 1.x AutoresetMode.SAME_STEP). Made by make_vec().")
      .def("reset", &VecEnv::reset,
           "Starts every env; returns obs (num_envs, obs_dim): a copy, or with copy=False the batch's read-only "
           "view, overwritten by the next step() or reset().")
      .def("step", &VecEnv::step, py::arg("actions"),
           "Steps every env; returns (obs, reward, terminated, truncated, info). With copy=False obs, reward, "
           "terminated and truncated are read-only views of the batch's columns (no copy), the same arrays at "
           "every call, overwritten by the next step() or reset(); info is new at every call.")
      .def("state", &VecEnv::state, "The internal states (num_envs, state_dim), float64 (a copy).")
      .def("set_state", &VecEnv::set_state, py::arg("env"), py::arg("state"),
           "Sets env's internal state (Pendulum: th, thdot; Acrobot: theta1, theta2, dtheta1, dtheta2) and its "
           "observation, at episode step 0.")
      .def_property_readonly("obs_feature_major", &VecEnv::obs_feature_major,
                             "The current observations as the batch holds them, (obs_dim, num_envs): a read-only "
                             "view without a copy, overwritten by the next step() or reset().")
      .def_property_readonly("single_observation_space", &VecEnv::observation_space)
      .def_property_readonly("single_action_space", &VecEnv::action_space)
      .def_property_readonly("num_envs", &VecEnv::num_envs)
      .def_property_readonly("obs_dim", &VecEnv::obs_dim)
      .def_property_readonly("task", [](const VecEnv& env) { return env.task().name; })
      .def_property_readonly("family", [](const VecEnv& env) { return env.task().family_name(); })
      .def_property_readonly("precision", &VecEnv::precision)
      .def_property_readonly("seed", &VecEnv::seed)
      .def_property_readonly("time_limit", &VecEnv::time_limit)
      .def_property("threads", &VecEnv::threads, &VecEnv::set_threads)
      .def_property_readonly("copy", &VecEnv::copy,
                             "Whether reset() and step() return copies (True) or views of the batch (False).")
      .def("__repr__", &VecEnv::repr);

  m.def("make_vec", &make_vec, py::arg("task"), py::arg("num_envs"), py::arg("seed") = 0,
        py::arg("precision") = "float", py::arg("threads") = 1, py::arg("tasks") = py::none(),
        py::arg("copy") = true,
        "A batch of num_envs environments of `task` (docs/python.md). copy=True (Gymnasium's default) makes "
        "step() and reset() return new arrays; copy=False returns read-only views of the batch's columns, "
        "valid until the next step() or reset().");
  m.def("task_names", &qshape::task_names, "Names of the built-in tasks.");

  bind_potential(m);
}
