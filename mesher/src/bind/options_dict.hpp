// bcc::MeshOptions from the Python options dict (keys of mesher.options.MeshOptions.core_dict();
// None means unset = the core's default). One helper for every binding that takes options.
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>

#include <string>

#include "base/common.hpp"
#include "base/options.hpp"

namespace bccbind {

namespace nb = nanobind;

inline bcc::MeshOptions options_from_dict(const nb::dict& d) {
  bcc::MeshOptions o;
  auto number = [](const std::string& key, nb::handle v) -> double {
    if (nb::isinstance<nb::bool_>(v)) throw bcc::InputError("option " + key + ": expected a number, got a bool");
    try {
      return nb::cast<double>(v);
    } catch (const nb::cast_error&) {
      throw bcc::InputError("option " + key + ": expected a number, got " +
                            nb::cast<std::string>(nb::str(v.type().attr("__name__"))));
    }
  };
  auto integer = [&](const std::string& key, nb::handle v) -> int64_t {
    const double x = number(key, v);
    if (x != double(int64_t(x))) throw bcc::InputError("option " + key + ": expected an integer");
    return int64_t(x);
  };
  auto text = [](const std::string& key, nb::handle v) -> std::string {
    if (!nb::isinstance<nb::str>(v)) throw bcc::InputError("option " + key + ": expected a string");
    return nb::cast<std::string>(v);
  };
  for (auto [k, v] : d) {
    if (!nb::isinstance<nb::str>(k)) throw bcc::InputError("option names must be strings");
    const std::string key = nb::cast<std::string>(k);
    if (v.is_none()) continue;
    if (key == "h_max") o.h_max = number(key, v);
    else if (key == "h_min") o.h_min = number(key, v);
    else if (key == "h_surface") o.h_surface = number(key, v);
    else if (key == "grading") o.grading = number(key, v);
    else if (key == "smooth_iterations") o.smooth_iterations = int(integer(key, v));
    else if (key == "smooth_exponent") o.smooth_exponent = number(key, v);
    else if (key == "shift_quality") o.shift_quality = number(key, v);
    else if (key == "roughness") o.roughness = number(key, v);
    else if (key == "roughness_voxel") o.roughness_voxel = number(key, v);
    else if (key == "max_tets") o.max_tets = integer(key, v);
    else if (key == "threads") o.threads = int(integer(key, v));
    else if (key == "orientation") {
      const std::string s = text(key, v);
      if (s == "aligned") o.orientation = bcc::Orientation::Aligned;
      else if (s == "rotated") o.orientation = bcc::Orientation::Rotated;
      else throw bcc::InputError("option orientation: '" + s + "' is not one of aligned, rotated");
    } else if (key == "material") {
      const std::string s = text(key, v);
      if (s == "inside") o.material = bcc::Material::Inside;
      else if (s == "outside") o.material = bcc::Material::Outside;
      else if (s == "both") o.material = bcc::Material::Both;
      else throw bcc::InputError("option material: '" + s + "' is not one of inside, outside, both");
    } else {
      throw bcc::InputError("unknown core option '" + key + "'");
    }
  }
  return o;
}

}  // namespace bccbind
