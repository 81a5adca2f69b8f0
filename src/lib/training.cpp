#include "qshape/training.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <stdexcept>

namespace qshape {

double EvalRecord::mean() const { return return_stats(returns).mean; }

ReturnStats return_stats(const std::vector<double>& returns) {
  if (returns.empty()) throw std::invalid_argument("return_stats: no returns");
  const double n = static_cast<double>(returns.size());
  const double mean = std::accumulate(returns.begin(), returns.end(), 0.0) / n;
  double squares = 0;
  for (double r : returns) squares += (r - mean) * (r - mean);
  const double std = returns.size() > 1 ? std::sqrt(squares / (n - 1)) : 0.0;
  const auto [min, max] = std::minmax_element(returns.begin(), returns.end());
  return {mean, std, *min, *max};
}

}  // namespace qshape
