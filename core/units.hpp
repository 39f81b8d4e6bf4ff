// Unit conversions (docs/model.md "Units"): the engine works in SI inside (Pa, m^3, s);
// pressures are reported in mmHg, volumes in ml, flows in ml/s.
#pragma once

namespace cvsid::units {
inline constexpr double mmHg = 133.322368;  // Pa per mmHg
inline constexpr double ml = 1e-6;          // m^3 per ml
inline constexpr double pi = 3.14159265358979323846;
}  // namespace cvsid::units
