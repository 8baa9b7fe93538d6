// bcc::MeshOptions from the Python options dict, and the table of core options as Python sees
// it. Both expand BCC_CORE_OPTIONS, generated from mesher/option_table.py (docs/architecture.md,
// "One declaration per option"), so a new option needs no line here. None means unset = the
// core's default. One helper for every binding that takes options.
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>

#include <cmath>
#include <string>
#include <type_traits>
#include <vector>

#include "base/common.hpp"
#include "base/options.hpp"

namespace bccbind {

namespace nb = nanobind;

struct OptionBounds {
  double lo;
  bool lo_open;
  double hi;
  bool hi_open;
};

inline std::string bound_text(double x) {
  std::string s = std::to_string(x);
  s.erase(s.find_last_not_of('0') + 1);
  if (!s.empty() && s.back() == '.') s.pop_back();
  return s;
}

inline void check_bounds(const std::string& key, double x, const OptionBounds& b) {
  const bool above = b.lo_open ? x > b.lo : x >= b.lo;
  const bool below = b.hi_open ? x < b.hi : x <= b.hi;
  if (!above) throw bcc::InputError("option " + key + ": must be " + (b.lo_open ? "> " : ">= ") + bound_text(b.lo));
  if (!below) throw bcc::InputError("option " + key + ": must be " + (b.hi_open ? "< " : "<= ") + bound_text(b.hi));
}

inline std::vector<std::string> split_choices(const char* choices) {
  std::vector<std::string> out;
  std::string cur;
  for (const char* c = choices; *c; ++c) {
    if (*c == ',') {
      out.push_back(cur);
      cur.clear();
    } else {
      cur += *c;
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

inline double option_number(const std::string& key, nb::handle v) {
  if (nb::isinstance<nb::bool_>(v)) throw bcc::InputError("option " + key + ": expected a number, got a bool");
  try {
    return nb::cast<double>(v);
  } catch (const nb::cast_error&) {
    throw bcc::InputError("option " + key + ": expected a number, got " +
                          nb::cast<std::string>(nb::str(v.type().attr("__name__"))));
  }
}

// One parser per KIND column of the table.
template <class T>
T parse_REAL(const std::string& key, nb::handle v, const OptionBounds& b, const char*) {
  const double x = option_number(key, v);
  check_bounds(key, x, b);
  return T(x);
}

template <class T>
T parse_INT(const std::string& key, nb::handle v, const OptionBounds& b, const char*) {
  const double x = option_number(key, v);
  if (x != double(int64_t(x))) throw bcc::InputError("option " + key + ": expected an integer");
  check_bounds(key, x, b);
  return T(int64_t(x));
}

template <class T>
T parse_COUNT(const std::string& key, nb::handle v, const OptionBounds& b, const char* choices) {
  return parse_INT<T>(key, v, b, choices);
}

template <class T>
T parse_CHOICE(const std::string& key, nb::handle v, const OptionBounds&, const char* choices) {
  if (!nb::isinstance<nb::str>(v)) throw bcc::InputError("option " + key + ": expected a string");
  const std::string s = nb::cast<std::string>(v);
  const std::vector<std::string> names = split_choices(choices);
  std::string all;
  for (std::size_t i = 0; i < names.size(); ++i) {
    if (names[i] == s) return static_cast<T>(int(i));
    all += (i ? ", " : "") + names[i];
  }
  throw bcc::InputError("option " + key + ": '" + s + "' is not one of " + all);
}

inline bcc::MeshOptions options_from_dict(const nb::dict& d) {
  bcc::MeshOptions o;
  for (auto [k, v] : d) {
    if (!nb::isinstance<nb::str>(k)) throw bcc::InputError("option names must be strings");
    const std::string key = nb::cast<std::string>(k);
    if (v.is_none()) continue;
    bool known = false;
#define BCC_OPTION_PARSE(name, kind, type, default_value, lo, lo_open, hi, hi_open, choices, help) \
  if (!known && key == #name) {                                                                   \
    o.name = parse_##kind<type>(key, v, OptionBounds{lo, lo_open, hi, hi_open}, choices);          \
    known = true;                                                                                 \
  }
    BCC_CORE_OPTIONS(BCC_OPTION_PARSE)
#undef BCC_OPTION_PARSE
    if (!known) throw bcc::InputError("unknown core option '" + key + "'");
  }
  return o;
}

// The value of a default as Python sees it: a choice by its name, a number as itself.
template <class T>
nb::object default_object(T value, const char* choices) {
  if constexpr (std::is_enum_v<T>) {
    return nb::str(split_choices(choices).at(std::size_t(value)).c_str());
  } else if constexpr (std::is_integral_v<T>) {
    return nb::int_(int64_t(value));
  } else {
    return nb::float_(double(value));
  }
}

// [{name, kind, default, min, min_exclusive, max, max_exclusive, choices, help}] as compiled
// into this core (0 = unset, infinite bound = none), for the test that both sides agree.
inline nb::list option_table() {
  nb::list out;
  const bcc::MeshOptions defaults;
#define BCC_OPTION_ROW(name, kind, type, default_value, lo, lo_open, hi, hi_open, choices, help) \
  {                                                                                                \
    nb::dict row;                                                                                  \
    row["name"] = #name;                                                                           \
    row["kind"] = #kind;                                                                           \
    row["default"] = default_object(defaults.name, choices);                                       \
    row["min"] = double(lo);                                                                       \
    row["min_exclusive"] = bool(lo_open);                                                          \
    row["max"] = double(hi);                                                                       \
    row["max_exclusive"] = bool(hi_open);                                                          \
    row["choices"] = choices;                                                                      \
    row["help"] = help;                                                                            \
    out.append(row);                                                                               \
  }
  BCC_CORE_OPTIONS(BCC_OPTION_ROW)
#undef BCC_OPTION_ROW
  return out;
}

}  // namespace bccbind
