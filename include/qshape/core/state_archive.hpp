// A training run's resumable state as named arrays of exact values, so that
// every layer can put its part in without knowing the file format
// (io/train_checkpoint.hpp stores it in HDF5).
#pragma once

#include <algorithm>
#include <cstdint>
#include <map>
#include <optional>
#include <span>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

namespace qshape {

class StateArchive {
 public:
  void put(const std::string& name, std::span<const float> values) {
    floats_[name].assign(values.begin(), values.end());
  }
  void put(const std::string& name, std::span<const double> values) {
    doubles_[name].assign(values.begin(), values.end());
  }
  // Integers of any width and signedness, kept as their 64-bit two's complement.
  template <class Int>
    requires std::is_integral_v<Int>
  void put(const std::string& name, std::span<const Int> values) {
    auto& to = ints_[name];
    to.clear();
    for (const Int v : values) to.push_back(static_cast<std::int64_t>(v));
  }
  void put_int(const std::string& name, std::int64_t value) { ints_[name] = {value}; }

  // The arrays by name; each throws std::runtime_error naming the entry if it
  // is missing or (with `size`) holds another number of values.
  const std::vector<float>& floats(const std::string& name, std::optional<std::size_t> size = std::nullopt) const {
    return checked(floats_, name, size);
  }
  const std::vector<double>& doubles(const std::string& name, std::optional<std::size_t> size = std::nullopt) const {
    return checked(doubles_, name, size);
  }
  const std::vector<std::int64_t>& ints(const std::string& name, std::optional<std::size_t> size = std::nullopt) const {
    return checked(ints_, name, size);
  }
  std::int64_t get_int(const std::string& name) const { return ints(name, 1)[0]; }
  // Copies entry `name` of exactly out.size() values into out, converting integers back.
  template <class T>
  void get(const std::string& name, std::span<T> out) const {
    if constexpr (std::is_same_v<T, float>) {
      const auto& v = floats(name, out.size());
      std::copy(v.begin(), v.end(), out.begin());
    } else if constexpr (std::is_same_v<T, double>) {
      const auto& v = doubles(name, out.size());
      std::copy(v.begin(), v.end(), out.begin());
    } else {
      const auto& v = ints(name, out.size());
      for (std::size_t i = 0; i < v.size(); ++i) out[i] = static_cast<T>(v[i]);
    }
  }

  const std::map<std::string, std::vector<float>>& all_floats() const { return floats_; }
  const std::map<std::string, std::vector<double>>& all_doubles() const { return doubles_; }
  const std::map<std::string, std::vector<std::int64_t>>& all_ints() const { return ints_; }

 private:
  template <class T>
  static const std::vector<T>& checked(const std::map<std::string, std::vector<T>>& map, const std::string& name,
                                       std::optional<std::size_t> size) {
    const auto it = map.find(name);
    if (it == map.end()) throw std::runtime_error("the saved state has no entry '" + name + "'");
    if (size && it->second.size() != *size)
      throw std::runtime_error("the saved state's entry '" + name + "' holds " + std::to_string(it->second.size()) +
                               " values, expected " + std::to_string(*size));
    return it->second;
  }

  std::map<std::string, std::vector<float>> floats_;
  std::map<std::string, std::vector<double>> doubles_;
  std::map<std::string, std::vector<std::int64_t>> ints_;
};

}  // namespace qshape
