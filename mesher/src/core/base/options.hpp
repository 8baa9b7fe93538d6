// Meshing options of the core. Every field comes from the one table of core options,
// mesher/option_table.py, which CMake turns into options_table.hpp (docs/architecture.md,
// "One declaration per option"); lengths are in physical units of the input.
#pragma once
#include "options_table.hpp"

namespace bcc {

struct MeshOptions {
#define BCC_OPTION_FIELD(name, kind, type, default_value, ...) type name = default_value;
  BCC_CORE_OPTIONS(BCC_OPTION_FIELD)
#undef BCC_OPTION_FIELD
};

}  // namespace bcc
