// Counter-based random streams: draw `counter` of the stream keyed `key` is a pure function of (key, counter), so
// results do not depend on the thread count or the batch split. The generator: docs/design.md, "Random streams".
#pragma once

#include <cstdint>

namespace qshape {

inline constexpr std::uint64_t kGoldenGamma = 0x9E3779B97F4A7C15ULL;

// SplitMix64 finaliser (Stafford's Mix13): a bijection on 64-bit words.
constexpr std::uint64_t mix64(std::uint64_t z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

// Stream domains: every user of randomness has its own, listed here so that
// no two collide (tests/test_rng checks they differ).
inline constexpr std::uint64_t kEnvResetDomain = 1;             // environment resets
inline constexpr std::uint64_t kDqnInitDomain = 11;             // DQN network initialisation
inline constexpr std::uint64_t kDqnAgentDomain = 12;            // DQN exploration and minibatches
inline constexpr std::uint64_t kDqnEvalSeedDomain = 13;         // DQN evaluation batches
inline constexpr std::uint64_t kActorCriticInitDomain = 21;     // actor (index 0) and critic i (1 + i) init
inline constexpr std::uint64_t kActorCriticAgentDomain = 22;    // warm-up, noise, minibatches, target noise
inline constexpr std::uint64_t kActorCriticEvalSeedDomain = 23; // actor-critic evaluation batches
inline constexpr std::uint64_t kSampleZDomain = 31;             // Z sampling policy draws
inline constexpr std::uint64_t kDirectInitDomain = 32;          // direct: fresh output rows of new torques
inline constexpr std::uint64_t kZSeedDomain = 41;               // a grid's Z sampling seeds
inline constexpr std::uint64_t kShuffledPotentialDomain = 51;   // the shuffled control's permutation
inline constexpr std::uint64_t kRandomEmbeddingDomain = 52;     // the random-embedding control's network
inline constexpr std::uint64_t kStreamDomains[] = {
    kEnvResetDomain,        kDqnInitDomain,         kDqnAgentDomain,         kDqnEvalSeedDomain,
    kActorCriticInitDomain, kActorCriticAgentDomain, kActorCriticEvalSeedDomain, kSampleZDomain,
    kDirectInitDomain,      kZSeedDomain,           kShuffledPotentialDomain, kRandomEmbeddingDomain};

// Key of stream `index` under `seed` (for example env index i of a batch).
// `domain` separates unrelated users of the same (seed, index), e.g. an
// environment's reset stream and the agent's sampling stream.
constexpr std::uint64_t stream_key(std::uint64_t seed, std::uint64_t index,
                                   std::uint64_t domain = 0) {
  return mix64(mix64(seed ^ (domain * 0xD1B54A32D192ED03ULL)) + mix64(index + kGoldenGamma));
}

// Draw number `counter` of stream `key`: 64 uniformly distributed bits.
constexpr std::uint64_t random_bits(std::uint64_t key, std::uint64_t counter) {
  return mix64(key + (counter + 1) * kGoldenGamma);
}

// Uniform double in [0, 1) from the top 53 bits.
constexpr double bits_to_unit_double(std::uint64_t bits) {
  return static_cast<double>(bits >> 11) * 0x1.0p-53;
}

// Uniform double in [low, high).
constexpr double uniform(std::uint64_t key, std::uint64_t counter, double low, double high) {
  return low + (high - low) * bits_to_unit_double(random_bits(key, counter));
}

// A stream with its own position, for sequential users (an agent, a buffer).
class RandomStream {
 public:
  explicit RandomStream(std::uint64_t key, std::uint64_t counter = 0) : key_(key), counter_(counter) {}
  std::uint64_t next_bits() { return random_bits(key_, counter_++); }
  double next_unit() { return bits_to_unit_double(next_bits()); }
  double next_uniform(double low, double high) { return low + (high - low) * next_unit(); }
  // Uniform integer in [0, n) (Lemire's multiply-shift; bias below 2^-32 for n < 2^32).
  std::uint64_t next_below(std::uint64_t n) {
    __extension__ using Wide = unsigned __int128;
    return static_cast<std::uint64_t>((static_cast<Wide>(next_bits()) * n) >> 64);
  }
  // Standard normal (Box-Muller, one value per two draws; no cached spare, so
  // the stream position alone is the full state).
  double next_normal();
  std::uint64_t key() const { return key_; }
  std::uint64_t counter() const { return counter_; }

 private:
  std::uint64_t key_;
  std::uint64_t counter_;
};

}  // namespace qshape
