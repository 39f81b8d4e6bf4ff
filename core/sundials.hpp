// Move-only RAII owners for the SUNDIALS 6.4 handles the integrators use, and a checker that
// turns a negative return code into LibraryError naming the call and the code.
// One SUNContext per simulation; never share one across threads.
#pragma once
#include <cvodes/cvodes.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include <string>
#include <utility>

#include "base/error.hpp"

namespace cvsid::sun {

// Throws LibraryError("<call> failed with code <rc>") when rc < 0.
void check(int rc, const char* call);

template <class H, void (*Free)(H)>
class Handle {
 public:
  Handle() = default;
  explicit Handle(H h) : h_(h) {}
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& o) noexcept : h_(std::exchange(o.h_, nullptr)) {}
  Handle& operator=(Handle&& o) noexcept {
    if (this != &o) { reset(); h_ = std::exchange(o.h_, nullptr); }
    return *this;
  }
  ~Handle() { reset(); }
  void reset() { if (h_) Free(h_); h_ = nullptr; }
  H get() const { return h_; }
  explicit operator bool() const { return h_ != nullptr; }

 private:
  H h_ = nullptr;
};

namespace detail {
inline void free_ctx(SUNContext c) { SUNContext_Free(&c); }
inline void free_nv(N_Vector v) { N_VDestroy(v); }
inline void free_mat(SUNMatrix m) { SUNMatDestroy(m); }
inline void free_ls(SUNLinearSolver s) { SUNLinSolFree(s); }
inline void free_cvode(void* m) { CVodeFree(&m); }
inline void free_nvarray(N_Vector* v) { (void)v; }
}  // namespace detail

using Context = Handle<SUNContext, detail::free_ctx>;
using Vector = Handle<N_Vector, detail::free_nv>;
using Matrix = Handle<SUNMatrix, detail::free_mat>;
using LinearSolver = Handle<SUNLinearSolver, detail::free_ls>;
using CvodeMem = Handle<void*, detail::free_cvode>;

Context make_context();
Vector make_vector(sunindextype n, SUNContext ctx);

// An owned array of N_Vectors (sensitivities), freed with N_VDestroyVectorArray.
class VectorArray {
 public:
  VectorArray() = default;
  VectorArray(int count, N_Vector like);
  VectorArray(const VectorArray&) = delete;
  VectorArray& operator=(const VectorArray&) = delete;
  VectorArray(VectorArray&& o) noexcept : v_(std::exchange(o.v_, nullptr)), n_(o.n_) {}
  VectorArray& operator=(VectorArray&& o) noexcept {
    std::swap(v_, o.v_);
    std::swap(n_, o.n_);
    return *this;
  }
  ~VectorArray();
  N_Vector* get() const { return v_; }
  N_Vector operator[](int i) const { return v_[i]; }
  int size() const { return n_; }

 private:
  N_Vector* v_ = nullptr;
  int n_ = 0;
};

}  // namespace cvsid::sun
