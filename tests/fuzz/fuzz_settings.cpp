// libFuzzer target: settings files and --set overrides on arbitrary bytes (tools/fuzz.sh).
#include "fuzz_input.hpp"
#include "qshape/agents/actor_critic.hpp"
#include "qshape/agents/dqn.hpp"
#include "qshape/core/settings.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace qshape;
  fuzz::refuse_or_read([&] {
    const auto entries = read_settings_file(fuzz::file_of(data, size));
    DqnConfig dqn;
    fuzz::refuse_or_read([&] { DqnConfig::schema().apply(dqn, entries); });
    ActorCriticConfig ac;
    ActorCriticConfig::schema().apply(ac, entries);
  });
  fuzz::refuse_or_read([&] {
    DqnConfig dqn;
    DqnConfig::schema().apply(dqn, {parse_setting_override(fuzz::text_of(data, size))});
  });
  return 0;
}
