// The transfer methods of the study and their variants, as types. A method
// is named on command lines, in grid files and in results by its label:
// the base method, then its non-default options joined by ':' in the order
// potential, terminal potential, direct optimiser, e.g. "shaping",
// "shaping:shuffled", "shaping:keep", "direct:carry",
// "direct+shaping:constant:keep:carry". docs/design.md ("Methods
// and controls") defines each.
#pragma once

#include <string>
#include <vector>

namespace qshape {

enum class Method { Scratch, Direct, Shaping, DirectShaping };

// The potential Phi of a shaping method: the paper's (z) or a control.
enum class PotentialKind { Z, Constant, Shuffled, RandomEmbedding, SourceValue };

// Phi at a terminal next state: zeroed (potential-based shaping) or kept.
enum class TerminalPotential { Zero, Keep };

// The optimiser a direct method starts with: fresh Adam state, or the
// source's (moments and step count, as Stable-Baselines3's load restores).
enum class DirectOptimizer { Fresh, Carry };

struct MethodSpec {
  Method method = Method::Scratch;
  PotentialKind potential = PotentialKind::Z;            // shaping methods only
  TerminalPotential terminal = TerminalPotential::Zero;  // shaping methods only
  DirectOptimizer optimizer = DirectOptimizer::Fresh;    // direct methods only

  bool uses_source_weights() const { return method == Method::Direct || method == Method::DirectShaping; }
  bool uses_shaping() const { return method == Method::Shaping || method == Method::DirectShaping; }
  // The canonical label (see the header comment).
  std::string label() const;
  bool operator==(const MethodSpec&) const = default;
};

// Parses a label; options may come in any order, each at most once, and only
// where they apply. Throws std::invalid_argument naming the label, the
// offending part and the known names.
MethodSpec parse_method(const std::string& label);

// Base method names in the study's order: scratch, direct, shaping, direct+shaping.
const std::vector<std::string>& method_names();
// Potential names: z, constant, shuffled, random-embedding, source-value.
const std::vector<std::string>& potential_names();

std::string method_name(Method method);
std::string potential_name(PotentialKind kind);
std::string terminal_potential_name(TerminalPotential terminal);  // "zero", "keep"
std::string direct_optimizer_name(DirectOptimizer optimizer);     // "fresh", "carry"
// Each throws std::invalid_argument naming the unknown name and the known ones.
PotentialKind potential_by_name(const std::string& name);
TerminalPotential terminal_potential_by_name(const std::string& name);

}  // namespace qshape
