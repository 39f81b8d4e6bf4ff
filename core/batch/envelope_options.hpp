// Options of the envelope-following integration (core/batch/envelope.hpp), apart so that
// option plumbing (fits, their results) needs no integrator templates.
#pragma once

namespace cvsid::batch {

struct EnvelopeOptions {
  // Extrapolation error allowed per jump: in each state's user unit (ml, ml/s, mmHg) and in the
  // beat readings (mmHg). The default keeps the Bruce test's readings within 0.1 mmHg of full
  // integration (tests/test_envelope.cpp).
  double tol = 0.002;
  int exact_beats = 3;            // exact beats between jumps (>= 2: the second difference needs 3 sections)
  int max_jump = 200;             // beats per jump at most
  double section_phase = 0.85;    // theta in [0.5, 0.95]: late diastole at any heart rate of the model
  // Throws InputError naming the field, value and rule.
  void validate() const;
};

}  // namespace cvsid::batch
