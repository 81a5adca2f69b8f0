#include "qshape/transfer/method.hpp"

#include <algorithm>
#include <stdexcept>

#include "qshape/core/text.hpp"

namespace qshape {

namespace {

const std::vector<std::string> kTerminalNames{"zero", "keep"};
const std::vector<std::string> kOptimizerNames{"fresh", "carry"};

// Index of `name` in `names`, or throws naming `what` and the known names.
std::size_t index_of(const std::string& name, const std::vector<std::string>& names, const std::string& what) {
  const auto it = std::find(names.begin(), names.end(), name);
  if (it == names.end()) throw std::invalid_argument("unknown " + what + " '" + name + "'; known: " + joined(names));
  return static_cast<std::size_t>(it - names.begin());
}

}  // namespace

const std::vector<std::string>& method_names() {
  static const std::vector<std::string> names{"scratch", "direct", "shaping", "direct+shaping"};
  return names;
}

const std::vector<std::string>& potential_names() {
  static const std::vector<std::string> names{"z", "constant", "shuffled", "random-embedding", "source-value"};
  return names;
}

std::string method_name(Method method) { return method_names()[static_cast<std::size_t>(method)]; }
std::string potential_name(PotentialKind kind) { return potential_names()[static_cast<std::size_t>(kind)]; }
std::string terminal_potential_name(TerminalPotential t) { return kTerminalNames[static_cast<std::size_t>(t)]; }
std::string direct_optimizer_name(DirectOptimizer o) { return kOptimizerNames[static_cast<std::size_t>(o)]; }

PotentialKind potential_by_name(const std::string& name) {
  return static_cast<PotentialKind>(index_of(name, potential_names(), "potential"));
}
TerminalPotential terminal_potential_by_name(const std::string& name) {
  return static_cast<TerminalPotential>(index_of(name, kTerminalNames, "terminal potential"));
}

std::string MethodSpec::label() const {
  std::vector<std::string> parts{method_name(method)};
  if (uses_shaping() && potential != PotentialKind::Z) parts.push_back(potential_name(potential));
  if (uses_shaping() && terminal != TerminalPotential::Zero) parts.push_back(terminal_potential_name(terminal));
  if (uses_source_weights() && optimizer != DirectOptimizer::Fresh) parts.push_back(direct_optimizer_name(optimizer));
  std::string label;
  for (const auto& part : parts) label.append(label.empty() ? "" : ":").append(part);
  return label;
}

MethodSpec parse_method(const std::string& label) {
  const auto fail = [&](const std::string& why) {
    throw std::invalid_argument("method '" + label + "': " + why);
  };
  std::vector<std::string> parts;
  for (std::size_t start = 0;;) {
    const std::size_t colon = label.find(':', start);
    parts.push_back(label.substr(start, colon == std::string::npos ? std::string::npos : colon - start));
    if (colon == std::string::npos) break;
    start = colon + 1;
  }
  const auto& names = method_names();
  const auto base = std::find(names.begin(), names.end(), parts[0]);
  if (base == names.end())
    throw std::invalid_argument("unknown method '" + parts[0] + "'" + (parts.size() > 1 ? " in '" + label + "'" : "") +
                                "; known methods: " + joined(names));
  MethodSpec spec;
  spec.method = static_cast<Method>(base - names.begin());
  bool potential = false, terminal = false, optimizer = false;
  const auto& potentials = potential_names();
  for (std::size_t i = 1; i < parts.size(); ++i) {
    const std::string& part = parts[i];
    const auto once = [&](bool& seen, const std::string& what) {
      if (seen) fail("gives the " + what + " twice");
      seen = true;
    };
    if (std::find(potentials.begin(), potentials.end(), part) != potentials.end()) {
      if (!spec.uses_shaping()) fail("'" + part + "' is a potential; only shaping methods take one");
      once(potential, "potential");
      spec.potential = potential_by_name(part);
    } else if (std::find(kTerminalNames.begin(), kTerminalNames.end(), part) != kTerminalNames.end()) {
      if (!spec.uses_shaping()) fail("'" + part + "' is a terminal potential; only shaping methods take one");
      once(terminal, "terminal potential");
      spec.terminal = terminal_potential_by_name(part);
    } else if (std::find(kOptimizerNames.begin(), kOptimizerNames.end(), part) != kOptimizerNames.end()) {
      if (!spec.uses_source_weights())
        fail("'" + part + "' is a direct optimiser; only methods that start from the source weights take one");
      once(optimizer, "direct optimiser");
      spec.optimizer = part == "carry" ? DirectOptimizer::Carry : DirectOptimizer::Fresh;
    } else {
      fail("unknown option '" + part + "'; options: potentials " + joined(potentials) + "; terminal potential " +
           joined(kTerminalNames) + "; direct optimiser " + joined(kOptimizerNames));
    }
  }
  return spec;
}

}  // namespace qshape
