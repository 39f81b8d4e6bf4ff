// A flat record of bytes for messages between processes (MPI): fields appended in order and
// read back in the same order, the exact bytes of each double, so a value computed on another
// rank arrives bit-identical. Host byte order: every rank of one run is the same machine type.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

namespace cvsid::fitting {

struct ByteWriter {
  std::vector<char> b;
  template <class T>
  void pod(T v) {
    const char* p = reinterpret_cast<const char*>(&v);
    b.insert(b.end(), p, p + sizeof v);
  }
  void str(const std::string& s) {
    pod<std::uint64_t>(s.size());
    b.insert(b.end(), s.begin(), s.end());
  }
  void vec(const std::vector<double>& v) { doubles(v.data(), v.size()); }
  void doubles(const double* v, std::size_t n) {
    pod<std::uint64_t>(n);
    const char* p = reinterpret_cast<const char*>(v);
    b.insert(b.end(), p, p + n * sizeof(double));
  }
};

// Throws std::runtime_error("<what>: truncated record") when the bytes run out.
struct ByteReader {
  const char* p;
  std::size_t left;
  const char* what = "record";
  [[noreturn]] void truncated() const { throw std::runtime_error(std::string(what) + ": truncated record"); }
  void need(std::size_t n) const {
    if (n > left) truncated();
  }
  template <class T>
  T pod() {
    need(sizeof(T));
    T v;
    std::memcpy(&v, p, sizeof v);
    p += sizeof v, left -= sizeof v;
    return v;
  }
  std::string str() {
    const auto n = pod<std::uint64_t>();
    need(n);
    std::string s(p, n);
    p += n, left -= n;
    return s;
  }
  std::vector<double> vec() {
    const auto n = pod<std::uint64_t>();
    if (n > left / sizeof(double)) truncated();
    std::vector<double> v(n);
    if (n > 0) std::memcpy(v.data(), p, n * sizeof(double));
    p += n * sizeof(double), left -= n * sizeof(double);
    return v;
  }
};

}  // namespace cvsid::fitting
