// cvsid::results::File — the one door to HDF5 in cvsid (schema: docs/schema.md).
//
// Contracts
// - Paths are absolute HDF5 paths ("/fit/estimate"); a path without a leading '/' is taken
//   relative to the root. Writers create missing intermediate groups.
// - Arrays are row-major (C order, as h5py/numpy show them): dims {N, P} means data[i*P + j].
//   An empty dims vector means 1-D of data.size(). Zero-size dimensions are allowed.
// - On disk: doubles are IEEE float64 LE, ints int64 LE, strings variable-length UTF-8 (no
//   embedded NULs). Non-empty datasets are chunked and shuffle+deflate(4)-compressed; zero-size
//   ones are contiguous (HDF5 cannot chunk a fixed zero extent). Row datasets (create_rows) are
//   chunked but uncompressed: see crash safety.
// - write_* replaces an existing dataset or attribute of the same name.
// - Errors: a failing HDF5 call throws cvsid::LibraryError naming the call, the file and the
//   object. Problems with the file's content (missing file, not HDF5, wrong schema, missing
//   dataset or attribute, wrong type class) throw cvsid::InputError naming the file and object.
//   Shape/size mismatches of the caller's arguments throw std::invalid_argument.
// - Thread-safety: none. Debian's HDF5 is the serial, non-thread-safe build; a File and all
//   Files of a process must be used from one thread at a time (gather results, then write).
// - Crash safety: create() flushes, so a killed run leaves a file that opens. Rows written with
//   write_rows() and followed by flush() survive a killed process (SIGKILL); rows and datasets
//   written after the last flush may be lost. HDF5 1.10 without SWMR gives no formal guarantee;
//   it holds in tests (600 randomized kills) because row chunks are uncompressed (fixed size,
//   rewritten in place, never moved) and files use free-space strategy NONE. Other datasets
//   written after the last flush may be lost. flush() does not fsync: power loss is not covered.
//   A write failure (full disk, file size limit) in the middle of a commit may leave a file
//   that does not open; commits that must survive one call reserve() first.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace cvsid::results {

enum class Mode { ReadOnly, ReadWrite };

// What File::reserve adds for the metadata of one commit's new objects (object headers, B-tree
// nodes, heaps: a few kB per dataset) on top of twice its data.
inline constexpr std::size_t kMetadataReserve = std::size_t{256} << 10;
enum class DType { Float64, Int64 };  // element type of a row dataset (create_rows)

// Provenance written as root attributes by File::create.
struct RootInfo {
  std::string engine_version;  // e.g. "0.1.0"
  std::string command_line;    // the full argv joined with spaces
  std::string config;          // the resolved configuration as text (TOML/JSON/key=value)
  std::string created_utc;     // ISO 8601 "YYYY-MM-DDTHH:MM:SSZ"; set by create(), ignored as input
};

// A dense row-major array read from a dataset; data.size() == product of dims.
template <class T>
struct Array {
  std::vector<T> data;
  std::vector<std::size_t> dims;
};

class File {
 public:
  // Creates (truncates) `path` and writes the root attributes (schema, schema_version,
  // engine_version, created_utc = now, command_line, config).
  // Throws InputError("<path>: cannot create output file (<reason>)") if it cannot be created.
  static File create(const std::string& path, const RootInfo& info);
  // Opens an existing results file. Throws InputError naming the path if it is missing, not
  // HDF5, or not schema "cvsid-results" with a supported schema_version.
  static File open(const std::string& path, Mode mode);

  File(File&& other) noexcept;
  File& operator=(File&& other) noexcept;
  File(const File&) = delete;
  File& operator=(const File&) = delete;
  ~File();  // closes; errors at close are swallowed — call close() to see them.

  void close();  // idempotent; throws LibraryError if HDF5 fails to close the file
  void flush();  // H5Fflush: metadata and raw-data caches to the OS (see crash safety above)
  // Allocates `bytes` on disk beyond the file's current end of allocation (fallocate with
  // FALLOC_FL_KEEP_SIZE: the file's size and bytes stay as they are) and checks the file size
  // limit (RLIMIT_FSIZE), before a commit writes anything. A full disk (ENOSPC) or the limit
  // (EFBIG) then fails here, with the file exactly as its last flush left it (a --resume
  // continues it), instead of in the middle of the commit's writes, where HDF5 may already have
  // updated metadata in place that points to blocks never written (the file no longer opens).
  // `bytes` must bound what the commit adds. LibraryError naming the file and the reason. A
  // file system without fallocate reserves nothing (the limit is still checked).
  void reserve(std::size_t bytes);
  const std::string& path() const { return path_; }
  bool writable() const { return writable_; }
  bool is_open() const { return id_ >= 0; }

  RootInfo read_root_info() const;

  // --- datasets (whole-array write/read) ---
  void write_doubles(const std::string& dset, const std::vector<double>& data,
                     std::vector<std::size_t> dims = {});
  void write_ints(const std::string& dset, const std::vector<std::int64_t>& data,
                  std::vector<std::size_t> dims = {});
  void write_strings(const std::string& dset, const std::vector<std::string>& data);  // 1-D
  Array<double> read_doubles(const std::string& dset) const;      // float or integer datasets
  Array<std::int64_t> read_ints(const std::string& dset) const;   // integer datasets only
  std::vector<std::string> read_strings(const std::string& dset) const;  // 1-D (or N-D, flattened)
  std::vector<std::size_t> shape(const std::string& dset) const;  // current extent

  // --- incremental row datasets (crash-safe studies) ---
  // Creates an extendable dataset of shape (0, ncols) — or (0) when ncols == 0 — with an
  // unlimited first dimension, chunked by chunk_rows rows (> 0), uncompressed (crash safety).
  void create_rows(const std::string& dset, std::size_t ncols, DType dtype,
                   std::size_t chunk_rows = 256);
  // The same with rows of any shape: (0, row_shape...), e.g. {P, P} for a (N, P, P) table; an
  // empty row_shape is the 1-D case. write_rows takes rows of product(row_shape) values.
  void create_rows(const std::string& dset, const std::vector<std::size_t>& row_shape, DType dtype,
                   std::size_t chunk_rows = 256);
  // Writes nrows rows (rows[r*ncols + c], ncols from the dataset, 1 if 1-D) starting at
  // row_offset, extending the first dimension when the rows reach past it. Rows never written
  // read back as 0. Values are converted by HDF5 if the dataset's dtype differs.
  void write_rows(const std::string& dset, std::size_t row_offset, const double* rows,
                  std::size_t nrows);
  void write_rows(const std::string& dset, std::size_t row_offset, const std::int64_t* rows,
                  std::size_t nrows);

  // --- groups and attributes (obj is any group or dataset; "/" is the root) ---
  void create_group(const std::string& group);  // with intermediates; no-op if it exists
  bool exists(const std::string& path) const;   // false also when an intermediate is missing
  std::vector<std::string> list(const std::string& group) const;  // child names, sorted
  bool has_attr(const std::string& obj, const std::string& name) const;
  void write_attr_string(const std::string& obj, const std::string& name, const std::string& v);
  void write_attr_double(const std::string& obj, const std::string& name, double v);
  void write_attr_int(const std::string& obj, const std::string& name, std::int64_t v);
  std::string read_attr_string(const std::string& obj, const std::string& name) const;
  double read_attr_double(const std::string& obj, const std::string& name) const;
  std::int64_t read_attr_int(const std::string& obj, const std::string& name) const;

 private:
  File(std::int64_t id, std::string path, bool writable);
  std::int64_t id_ = -1;  // the hid_t of the open file (hid_t is int64_t in HDF5 >= 1.10)
  std::string path_;
  bool writable_ = false;
};

}  // namespace cvsid::results
