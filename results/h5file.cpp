// HDF5 C API behind cvsid::results::File. Every HDF5 handle is owned by a scoped Handle; every
// return code goes through Op::check/own, which turn a negative code into LibraryError with the
// call, the file, the object and HDF5's innermost error description.
#include "results/h5file.hpp"

#include <fcntl.h>
#include <hdf5.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <initializer_list>
#include <stdexcept>
#include <type_traits>
#include <utility>

#include "base/error.hpp"
#include "results/schema.hpp"

static_assert(std::is_same_v<hid_t, std::int64_t>, "File stores hid_t as int64_t (HDF5 >= 1.10)");

namespace cvsid::results {
namespace {

// HDF5 closes every open file again at exit (H5_term_library). A file whose close failed (a
// write error: disk full, file size limit) stays in HDF5's table half closed, and closing it
// there crashes (SIGSEGV in H5F__close_cb, HDF5 1.10) after the clean error was printed. Every
// File is closed by RAII before exit, so the exit handler has nothing left to do: it is never
// registered. (Must run before the first HDF5 call; static initialisation does.)
const bool kNoExitHandler = [] {
  H5dont_atexit();
  return true;
}();

// HDF5 prints its error stack to stderr by default. We report errors as exceptions instead, so
// printing is off while a File method runs (restored after; nesting is harmless).
class QuietErrors {
 public:
  QuietErrors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~QuietErrors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

// The most specific (innermost) description on the error stack, then clears the stack. For OS
// failures HDF5 embeds "error message = '<strerror>'"; that part alone is what a user needs.
std::string h5_reason() {
  std::string out;
  auto innermost = [](unsigned n, const H5E_error2_t* e, void* s) -> herr_t {
    if (n == 0 && e->desc) *static_cast<std::string*>(s) = e->desc;
    return 0;
  };
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, innermost, &out);
  H5Eclear2(H5E_DEFAULT);
  const std::string key = "error message = '";
  if (auto b = out.find(key); b != std::string::npos) {
    b += key.size();
    if (auto e = out.find('\'', b); e != std::string::npos) return out.substr(b, e - b);
  }
  return out;
}

// A scoped hid_t with its close function (H5Dclose, H5Sclose, ...).
class Handle {
 public:
  using Closer = herr_t (*)(hid_t);
  Handle(hid_t id, Closer close) : id_(id), close_(close) {}
  Handle(Handle&& o) noexcept : id_(std::exchange(o.id_, -1)), close_(o.close_) {}
  Handle& operator=(Handle&& o) noexcept {
    std::swap(id_, o.id_);
    std::swap(close_, o.close_);
    return *this;
  }
  ~Handle() {
    if (id_ >= 0) close_(id_);  // close failures of scoped helpers are not actionable
  }
  hid_t get() const { return id_; }

 private:
  hid_t id_;
  Closer close_;
};

// Context of one operation, so every error names the file and the object (and attribute).
struct Op {
  const std::string& file;
  std::string obj;
  std::string attr;

  [[noreturn]] void fail(const char* call, long long code) const {
    std::string msg = std::string(call) + " failed (code " + std::to_string(code) + ") on '" +
                      file + "', object '" + obj + "'";
    if (!attr.empty()) msg += ", attribute '" + attr + "'";
    if (std::string r = h5_reason(); !r.empty()) msg += ": " + r;
    throw LibraryError(msg);
  }
  template <class T>
  T check(T rc, const char* call) const {
    if (rc < 0) fail(call, static_cast<long long>(rc));
    return rc;
  }
  Handle own(hid_t id, Handle::Closer close, const char* call) const {
    return Handle(check(id, call), close);
  }
  std::string where() const {  // "'/fit/x'" or "attribute 'units' on '/fit/x'"
    return attr.empty() ? "'" + obj + "'" : "attribute '" + attr + "' on '" + obj + "'";
  }
  [[noreturn]] void not_found(const char* what) const {  // what: "dataset", "group", "object"
    throw InputError(file + ": " + what + " '" + obj + "' not found");
  }
};

// "fit/x" -> "/fit/x", "/fit/" -> "/fit", "" -> "/".
std::string norm(const std::string& p) {
  std::string s = (p.empty() || p[0] != '/') ? "/" + p : p;
  while (s.size() > 1 && s.back() == '/') s.pop_back();
  return s;
}

std::size_t product(const std::vector<hsize_t>& dims) {
  std::size_t n = 1;
  for (hsize_t d : dims) n *= static_cast<std::size_t>(d);
  return n;
}

// H5Lexists fails unless every intermediate link exists and is a group, so walk the prefixes.
bool link_exists(hid_t file, const Op& op) {
  const std::string& p = op.obj;
  if (p == "/") return true;
  for (std::size_t pos = 1;;) {
    const std::size_t next = p.find('/', pos);
    const std::string prefix = p.substr(0, next);
    if (op.check(H5Lexists(file, prefix.c_str(), H5P_DEFAULT), "H5Lexists") <= 0) return false;
    if (next == std::string::npos) return true;
    Handle o(op.check(H5Oopen(file, prefix.c_str(), H5P_DEFAULT), "H5Oopen"), H5Oclose);
    if (H5Iget_type(o.get()) != H5I_GROUP) return false;  // "/fit/cost/x" below a dataset
    pos = next + 1;
  }
}

// Link-creation properties: create missing intermediate groups ("/fit/traces/P00100/time_s").
Handle intermediate_lcpl(const Op& op) {
  Handle lcpl = op.own(H5Pcreate(H5P_LINK_CREATE), H5Pclose, "H5Pcreate(LINK_CREATE)");
  op.check(H5Pset_create_intermediate_group(lcpl.get(), 1), "H5Pset_create_intermediate_group");
  return lcpl;
}

// Chunks of at most ~16 Ki elements (128 KiB of doubles): halve the largest dimension until it
// fits, which keeps whole rows together for narrow tables (h5py's heuristic, simplified).
std::vector<hsize_t> guess_chunk(std::vector<hsize_t> chunk) {
  constexpr std::size_t kTarget = 16384;
  while (product(chunk) > kTarget) {
    auto& big = *std::max_element(chunk.begin(), chunk.end());
    big = (big + 1) / 2;
  }
  return chunk;
}

void set_compression(const Op& op, hid_t dcpl, const std::vector<hsize_t>& chunk) {
  op.check(H5Pset_chunk(dcpl, static_cast<int>(chunk.size()), chunk.data()), "H5Pset_chunk");
  op.check(H5Pset_shuffle(dcpl), "H5Pset_shuffle");  // byte shuffle: doubles compress far better
  op.check(H5Pset_deflate(dcpl, 4), "H5Pset_deflate");
}

// Variable-length string type (UTF-8 unless told otherwise), usable as file and memory type.
Handle vlen_string(const Op& op, H5T_cset_t cset = H5T_CSET_UTF8) {
  Handle t = op.own(H5Tcopy(H5T_C_S1), H5Tclose, "H5Tcopy(H5T_C_S1)");
  op.check(H5Tset_size(t.get(), H5T_VARIABLE), "H5Tset_size");
  op.check(H5Tset_cset(t.get(), cset), "H5Tset_cset");
  return t;
}

std::vector<hsize_t> to_hsize(const std::vector<std::size_t>& dims, std::size_t n,
                              const Op& op) {
  // (No push_back into a range-constructed vector here: GCC 12 -Wfree-nonheap-object false alarm.)
  std::vector<hsize_t> h = dims.empty() ? std::vector<hsize_t>{static_cast<hsize_t>(n)}
                                        : std::vector<hsize_t>(dims.begin(), dims.end());
  if (product(h) != n)
    throw std::invalid_argument(op.file + ": '" + op.obj + "': dims hold " +
                                std::to_string(product(h)) + " elements, data has " +
                                std::to_string(n));
  return h;
}

// Replaces any existing dataset at op.obj with a new one and writes buf (nullptr if empty).
void write_dataset(hid_t file, const Op& op, const std::vector<hsize_t>& dims, hid_t file_type,
                   hid_t mem_type, const void* buf) {
  if (link_exists(file, op)) op.check(H5Ldelete(file, op.obj.c_str(), H5P_DEFAULT), "H5Ldelete");
  Handle space = op.own(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr),
                        H5Sclose, "H5Screate_simple");
  Handle dcpl = op.own(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "H5Pcreate(DATASET_CREATE)");
  const std::size_t n = product(dims);
  if (n > 0) set_compression(op, dcpl.get(), guess_chunk(dims));  // a 0 extent cannot be chunked
  Handle lcpl = intermediate_lcpl(op);
  Handle ds = op.own(H5Dcreate2(file, op.obj.c_str(), file_type, space.get(), lcpl.get(),
                                dcpl.get(), H5P_DEFAULT),
                     H5Dclose, "H5Dcreate2");
  if (n > 0)
    op.check(H5Dwrite(ds.get(), mem_type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf), "H5Dwrite");
}

struct OpenDataset {
  Handle ds, space, type;
  std::vector<hsize_t> dims;
};

OpenDataset open_dataset(hid_t file, const Op& op) {
  if (!link_exists(file, op)) op.not_found("dataset");
  Handle ds = op.own(H5Dopen2(file, op.obj.c_str(), H5P_DEFAULT), H5Dclose, "H5Dopen2");
  Handle space = op.own(H5Dget_space(ds.get()), H5Sclose, "H5Dget_space");
  Handle type = op.own(H5Dget_type(ds.get()), H5Tclose, "H5Dget_type");
  std::vector<hsize_t> dims(
      op.check(H5Sget_simple_extent_ndims(space.get()), "H5Sget_simple_extent_ndims"));
  op.check(H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr),
           "H5Sget_simple_extent_dims");
  return {std::move(ds), std::move(space), std::move(type), std::move(dims)};
}

void require_class(const Op& op, hid_t type, std::initializer_list<H5T_class_t> ok,
                   const char* expected) {
  const H5T_class_t c = H5Tget_class(type);
  if (c == H5T_NO_CLASS) op.fail("H5Tget_class", -1);
  for (H5T_class_t k : ok)
    if (c == k) return;
  const char* name = c == H5T_INTEGER ? "integer" : c == H5T_FLOAT ? "float"
                   : c == H5T_STRING  ? "string"  : "non-numeric";
  throw InputError(op.file + ": " + op.where() + " holds " + name + " values, expected " +
                   expected);
}

// Reads n string elements of `type` (variable or fixed length) through read(mem_type, buf), for
// datasets and attributes alike.
template <class Read>
std::vector<std::string> read_string_values(const Op& op, hid_t type, hid_t space, std::size_t n,
                                            Read read) {
  require_class(op, type, {H5T_STRING}, "strings");
  const H5T_cset_t cset = H5Tget_cset(type);
  if (cset < 0) op.fail("H5Tget_cset", cset);
  std::vector<std::string> out;
  out.reserve(n);
  const htri_t var = op.check(H5Tis_variable_str(type), "H5Tis_variable_str");
  if (var > 0) {
    Handle mem = vlen_string(op, cset);
    std::vector<char*> buf(n, nullptr);
    if (n > 0) op.check(read(mem.get(), buf.data()), "H5Dread/H5Aread(vlen string)");
    for (const char* s : buf) out.emplace_back(s ? s : "");
    if (n > 0) op.check(H5Dvlen_reclaim(mem.get(), space, H5P_DEFAULT, buf.data()),
                        "H5Dvlen_reclaim");
  } else {  // fixed length (e.g. numpy bytes written by h5py): same size and padding in memory
    const std::size_t size = H5Tget_size(type);
    if (size == 0) op.fail("H5Tget_size", 0);
    const H5T_str_t pad = H5Tget_strpad(type);
    Handle mem = op.own(H5Tcopy(H5T_C_S1), H5Tclose, "H5Tcopy(H5T_C_S1)");
    op.check(H5Tset_size(mem.get(), size), "H5Tset_size");
    op.check(H5Tset_cset(mem.get(), cset), "H5Tset_cset");
    op.check(H5Tset_strpad(mem.get(), pad), "H5Tset_strpad");
    std::vector<char> buf(n * size);
    if (n > 0) op.check(read(mem.get(), buf.data()), "H5Dread/H5Aread(fixed string)");
    for (std::size_t i = 0; i < n; ++i) {
      const char* s = buf.data() + i * size;
      std::string v(s, strnlen(s, size));
      if (pad == H5T_STR_SPACEPAD) v.erase(v.find_last_not_of(' ') + 1);
      out.push_back(std::move(v));
    }
  }
  return out;
}

void write_attr(hid_t file, const Op& op, hid_t file_type, hid_t mem_type, const void* buf) {
  if (!link_exists(file, op)) op.not_found("object");
  const char* obj = op.obj.c_str();
  const char* name = op.attr.c_str();
  if (op.check(H5Aexists_by_name(file, obj, name, H5P_DEFAULT), "H5Aexists_by_name") > 0)
    op.check(H5Adelete_by_name(file, obj, name, H5P_DEFAULT), "H5Adelete_by_name");
  Handle space = op.own(H5Screate(H5S_SCALAR), H5Sclose, "H5Screate(SCALAR)");
  Handle a = op.own(
      H5Acreate_by_name(file, obj, name, file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT,
                        H5P_DEFAULT),
      H5Aclose, "H5Acreate_by_name");
  op.check(H5Awrite(a.get(), mem_type, buf), "H5Awrite");
}

struct OpenAttr {
  Handle attr, space, type;
};

OpenAttr open_attr(hid_t file, const Op& op) {
  if (!link_exists(file, op)) op.not_found("object");
  if (op.check(H5Aexists_by_name(file, op.obj.c_str(), op.attr.c_str(), H5P_DEFAULT),
               "H5Aexists_by_name") <= 0)
    throw InputError(op.file + ": attribute '" + op.attr + "' on '" + op.obj + "' not found");
  Handle a = op.own(H5Aopen_by_name(file, op.obj.c_str(), op.attr.c_str(), H5P_DEFAULT,
                                    H5P_DEFAULT),
                    H5Aclose, "H5Aopen_by_name");
  Handle space = op.own(H5Aget_space(a.get()), H5Sclose, "H5Aget_space");
  Handle type = op.own(H5Aget_type(a.get()), H5Tclose, "H5Aget_type");
  const hssize_t n = op.check(H5Sget_simple_extent_npoints(space.get()), "H5Sget_simple_extent_npoints");
  if (n != 1)
    throw InputError(op.file + ": attribute '" + op.attr + "' on '" + op.obj + "' has " +
                     std::to_string(n) + " elements, expected a scalar");
  return {std::move(a), std::move(space), std::move(type)};
}

std::string utc_now_iso8601() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

}  // namespace

// ---------------------------------------------------------------- lifetime

File::File(std::int64_t id, std::string path, bool writable)
    : id_(id), path_(std::move(path)), writable_(writable) {}

File::File(File&& o) noexcept
    : id_(std::exchange(o.id_, -1)), path_(std::move(o.path_)), writable_(o.writable_), reserved_(o.reserved_) {}

File& File::operator=(File&& o) noexcept {
  if (this != &o) {
    if (id_ >= 0) {
      QuietErrors quiet;
      H5Fclose(id_);
    }
    id_ = std::exchange(o.id_, -1);
    path_ = std::move(o.path_);
    writable_ = o.writable_;
    reserved_ = o.reserved_;
  }
  return *this;
}

File::~File() {
  if (id_ >= 0) {
    QuietErrors quiet;
    H5Fclose(id_);  // a destructor cannot report; close() does
  }
}

void File::close() {
  if (id_ < 0) return;
  QuietErrors quiet;
  const hid_t id = std::exchange(id_, -1);
  Op{path_, "/", ""}.check(H5Fclose(id), "H5Fclose");
  // The blocks reserve() allocated beyond the end stay allocated (not counted in the size) until
  // a truncate, also one to the same size (ext4, tmpfs): a finished file takes only its bytes.
  struct stat st {};
  if (reserved_ && (::stat(path_.c_str(), &st) != 0 || ::truncate(path_.c_str(), st.st_size) != 0))
    throw LibraryError(path_ + ": cannot release the space reserved beyond its end (" + std::strerror(errno) + ")");
}

void File::flush() {
  if (id_ < 0) throw std::logic_error(path_ + ": flush on a closed results file");
  QuietErrors quiet;
  Op{path_, "/", ""}.check(H5Fflush(id_, H5F_SCOPE_LOCAL), "H5Fflush");
}

void File::reserve(std::size_t bytes) {
  if (id_ < 0) throw std::logic_error(path_ + ": reserve on a closed results file");
  QuietErrors quiet;
  haddr_t eoa = 0;  // where HDF5 allocates next: every new object of the commit lands beyond it
  Op{path_, "/", ""}.check(H5Fget_eoa(id_, &eoa), "H5Fget_eoa");
  auto fail = [&](const std::string& why) {
    throw LibraryError(path_ + ": cannot reserve " + std::to_string(bytes) + " bytes for the next write (" + why +
                       "); the file is as its last commit left it");
  };
  // The file size limit (ulimit -f) applies to every write beyond it, allocated or not.
  struct rlimit lim {};
  if (::getrlimit(RLIMIT_FSIZE, &lim) == 0 && lim.rlim_cur != RLIM_INFINITY && eoa + bytes > lim.rlim_cur)
    fail(std::string(std::strerror(EFBIG)) + ": the file size limit is " + std::to_string(lim.rlim_cur) + " bytes");
  if (bytes == 0) return;
  // The blocks beyond the end, without changing the file's size (HDF5 sees the same file).
  const int fd = ::open(path_.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd < 0) fail(std::string("cannot open: ") + std::strerror(errno));
  const int rc = ::fallocate(fd, FALLOC_FL_KEEP_SIZE, static_cast<off_t>(eoa), static_cast<off_t>(bytes));
  const int e = errno;
  ::close(fd);
  if (rc == 0) reserved_ = true;
  if (rc != 0 && e != EOPNOTSUPP && e != ENOSYS) fail(std::strerror(e));  // no fallocate: nothing to reserve with
}

// Every public method starts with this: a closed File or a write to a read-only one is a bug.
#define CVSID_FILE_GUARD(write)                                                         \
  if (id_ < 0) throw std::logic_error(path_ + ": use of a closed results file");        \
  if ((write) && !writable_) throw std::logic_error(path_ + ": results file is read-only"); \
  QuietErrors quiet_

File File::create(const std::string& path, const RootInfo& info) {
  QuietErrors quiet;
  // Crash safety (see the header): HDF5 normally reuses space freed in this session. A partly
  // filled compressed chunk that is rewritten after a flush moves (its size changes), and reuse
  // of its old place would overwrite bytes that the flushed on-disk index still points to — a
  // killed run then fails with "inflate() failed" on rows it had flushed. Strategy NONE never
  // reuses freed space (a rewritten chunk leaks its old bytes; h5repack reclaims them).
  // Otherwise the default (earliest) format: the 1.10 "latest"/SWMR superblock records "open for
  // writing", so a killed writer would leave a file that needs h5clear before it can be reopened.
  const Op op{path, "/", ""};
  Handle fcpl = op.own(H5Pcreate(H5P_FILE_CREATE), H5Pclose, "H5Pcreate(FILE_CREATE)");
  op.check(H5Pset_file_space_strategy(fcpl.get(), H5F_FSPACE_STRATEGY_NONE, 0, 1),
           "H5Pset_file_space_strategy");
  std::error_code ec;
  const bool existed = std::filesystem::exists(path, ec);
  const hid_t id = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl.get(), H5P_DEFAULT);
  if (id < 0) {
    std::string reason = h5_reason();
    if (reason.empty()) reason = "unknown HDF5 error";
    // The name could be created but not written (a full disk, a file size limit): an I/O failure,
    // and the empty file it left is no results file (nor a state --resume could continue).
    if (!existed && std::filesystem::exists(path, ec)) {
      std::filesystem::remove(path, ec);
      throw LibraryError(path + ": cannot write output file (" + reason + ")");
    }
    throw InputError(path + ": cannot create output file (" + reason + ")");
  }
  File f(id, path, true);
  try {
    f.write_attr_string("/", std::string(schema::kAttrSchema), std::string(schema::kName));
    f.write_attr_int("/", std::string(schema::kAttrSchemaVersion), schema::kVersion);
    f.write_attr_string("/", std::string(schema::kAttrEngineVersion), info.engine_version);
    f.write_attr_string("/", std::string(schema::kAttrCreatedUtc), utc_now_iso8601());
    f.write_attr_string("/", std::string(schema::kAttrCommandLine), info.command_line);
    f.write_attr_string("/", std::string(schema::kAttrConfig), info.config);
    f.flush();  // a run killed before its first flush still leaves an openable file
  } catch (const std::exception& e) {
    try {
      f.close();
    } catch (const std::exception&) {  // the write error above is the one to report
    }
    std::filesystem::remove(path, ec);  // not a results file: nothing to resume from
    throw LibraryError(path + ": cannot write output file (" + e.what() + ")");
  }
  return f;
}

File File::open(const std::string& path, Mode mode) {
  QuietErrors quiet;
  std::error_code ec;
  if (!std::filesystem::exists(path, ec))
    throw InputError(path + ": cannot open results file (no such file)");
  if (!std::filesystem::is_regular_file(path, ec))  // a FIFO would block HDF5's open forever
    throw InputError(path + ": cannot open results file (not a regular file)");
  const htri_t is_h5 = H5Fis_hdf5(path.c_str());
  if (is_h5 == 0) throw InputError(path + ": cannot open results file (not an HDF5 file)");
  const bool rw = mode == Mode::ReadWrite;
  const hid_t id = is_h5 < 0 ? is_h5
                             : H5Fopen(path.c_str(), rw ? H5F_ACC_RDWR : H5F_ACC_RDONLY,
                                       H5P_DEFAULT);
  if (id < 0) throw InputError(path + ": cannot open results file (" + h5_reason() + ")");
  File f(id, path, rw);
  const std::string sa(schema::kAttrSchema), va(schema::kAttrSchemaVersion);
  bool has_schema = false, has_version = false;
  try {  // a damaged file (e.g. killed before its first flush) fails here: the file's fault
    has_schema = f.has_attr("/", sa);
    has_version = f.has_attr("/", va);
  } catch (const LibraryError& e) {
    throw InputError(path + ": cannot read results file (" + e.what() + ")");
  }
  if (!has_schema)
    throw InputError(path + ": not a cvsid results file (no root attribute 'schema')");
  if (const std::string s = f.read_attr_string("/", sa); s != schema::kName)
    throw InputError(path + ": schema is '" + s + "', expected '" + std::string(schema::kName) +
                     "'");
  const std::int64_t v = has_version ? f.read_attr_int("/", va) : -1;
  if (v < 1 || v > schema::kVersion)
    throw InputError(path + ": schema_version " + std::to_string(v) +
                     " is not supported (this build reads 1.." +
                     std::to_string(schema::kVersion) + ")");
  return f;
}

RootInfo File::read_root_info() const {
  CVSID_FILE_GUARD(false);
  return {read_attr_string("/", std::string(schema::kAttrEngineVersion)),
          read_attr_string("/", std::string(schema::kAttrCommandLine)),
          read_attr_string("/", std::string(schema::kAttrConfig)),
          read_attr_string("/", std::string(schema::kAttrCreatedUtc))};
}

// ---------------------------------------------------------------- datasets

void File::write_doubles(const std::string& dset, const std::vector<double>& data,
                         std::vector<std::size_t> dims) {
  write_doubles_view(dset, data, std::move(dims));
}

void File::write_doubles_view(const std::string& dset, std::span<const double> data, std::vector<std::size_t> dims) {
  CVSID_FILE_GUARD(true);
  const Op op{path_, norm(dset), ""};
  write_dataset(id_, op, to_hsize(dims, data.size(), op), H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE,
                data.data());
}

void File::write_ints(const std::string& dset, const std::vector<std::int64_t>& data,
                      std::vector<std::size_t> dims) {
  CVSID_FILE_GUARD(true);
  const Op op{path_, norm(dset), ""};
  write_dataset(id_, op, to_hsize(dims, data.size(), op), H5T_STD_I64LE, H5T_NATIVE_INT64,
                data.data());
}

void File::write_strings(const std::string& dset, const std::vector<std::string>& data) {
  CVSID_FILE_GUARD(true);
  const Op op{path_, norm(dset), ""};
  std::vector<const char*> ptrs;
  ptrs.reserve(data.size());
  for (const std::string& s : data) {
    if (s.find('\0') != std::string::npos)
      throw std::invalid_argument(path_ + ": '" + op.obj + "': string with an embedded NUL");
    ptrs.push_back(s.c_str());
  }
  Handle type = vlen_string(op);
  write_dataset(id_, op, {data.size()}, type.get(), type.get(), ptrs.data());
}

Array<double> File::read_doubles(const std::string& dset) const {
  CVSID_FILE_GUARD(false);
  const Op op{path_, norm(dset), ""};
  OpenDataset d = open_dataset(id_, op);
  require_class(op, d.type.get(), {H5T_FLOAT, H5T_INTEGER}, "numbers");
  Array<double> out{std::vector<double>(product(d.dims)), {d.dims.begin(), d.dims.end()}};
  if (!out.data.empty())
    op.check(H5Dread(d.ds.get(), H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT,
                     out.data.data()),
             "H5Dread");
  return out;
}

Array<std::int64_t> File::read_ints(const std::string& dset) const {
  CVSID_FILE_GUARD(false);
  const Op op{path_, norm(dset), ""};
  OpenDataset d = open_dataset(id_, op);
  require_class(op, d.type.get(), {H5T_INTEGER}, "integers");  // no silent float truncation
  Array<std::int64_t> out{std::vector<std::int64_t>(product(d.dims)),
                          {d.dims.begin(), d.dims.end()}};
  if (!out.data.empty())
    op.check(H5Dread(d.ds.get(), H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT,
                     out.data.data()),
             "H5Dread");
  return out;
}

std::vector<std::string> File::read_strings(const std::string& dset) const {
  CVSID_FILE_GUARD(false);
  const Op op{path_, norm(dset), ""};
  OpenDataset d = open_dataset(id_, op);
  const hid_t ds = d.ds.get();
  return read_string_values(op, d.type.get(), d.space.get(), product(d.dims),
                            [ds](hid_t mem, void* buf) {
                              return H5Dread(ds, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf);
                            });
}

std::vector<std::size_t> File::shape(const std::string& dset) const {
  CVSID_FILE_GUARD(false);
  OpenDataset d = open_dataset(id_, Op{path_, norm(dset), ""});
  return {d.dims.begin(), d.dims.end()};
}

// ---------------------------------------------------------------- row datasets

void File::create_rows(const std::string& dset, std::size_t ncols, DType dtype,
                       std::size_t chunk_rows) {
  create_rows(dset, ncols > 0 ? std::vector<std::size_t>{ncols} : std::vector<std::size_t>{}, dtype, chunk_rows);
}

void File::create_rows(const std::string& dset, const std::vector<std::size_t>& row_shape, DType dtype,
                       std::size_t chunk_rows) {
  CVSID_FILE_GUARD(true);
  const Op op{path_, norm(dset), ""};
  if (chunk_rows == 0) throw std::invalid_argument(path_ + ": '" + op.obj + "': chunk_rows 0");
  std::vector<hsize_t> dims{0}, maxdims{H5S_UNLIMITED}, chunk{chunk_rows};
  for (std::size_t n : row_shape) {
    dims.push_back(n);
    maxdims.push_back(n);
    chunk.push_back(std::max<std::size_t>(n, 1));
  }
  if (link_exists(id_, op)) op.check(H5Ldelete(id_, op.obj.c_str(), H5P_DEFAULT), "H5Ldelete");
  Handle space = op.own(H5Screate_simple(static_cast<int>(dims.size()), dims.data(),
                                         maxdims.data()),
                        H5Sclose, "H5Screate_simple");
  Handle dcpl = op.own(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "H5Pcreate(DATASET_CREATE)");
  // Chunked but NOT compressed, on purpose: a compressed chunk that was flushed half full
  // changes size when more rows fill it, so HDF5 moves it and may reuse its old bytes (freed
  // space next to an allocation block is reused even with strategy NONE) while the flushed
  // on-disk index still points there. A run killed then loses the flushed rows ("inflate()
  // failed" — reproduced by FlushedRowsSurviveSigkill). Fixed-size chunks are rewritten in
  // place with the flushed rows' bytes unchanged.
  op.check(H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()),
           "H5Pset_chunk");
  Handle lcpl = intermediate_lcpl(op);
  const hid_t type = dtype == DType::Float64 ? H5T_IEEE_F64LE : H5T_STD_I64LE;
  op.own(H5Dcreate2(id_, op.obj.c_str(), type, space.get(), lcpl.get(), dcpl.get(), H5P_DEFAULT),
         H5Dclose, "H5Dcreate2");
}

namespace {
void write_rows_impl(hid_t file, const Op& op, std::size_t row_offset, hid_t mem_type,
                     const void* rows, std::size_t nrows) {
  OpenDataset d = open_dataset(file, op);
  if (d.dims.empty()) throw std::invalid_argument(op.file + ": '" + op.obj + "' is not a row dataset");
  if (nrows == 0) return;
  if (rows == nullptr) throw std::invalid_argument(op.file + ": '" + op.obj + "': null rows");
  if (row_offset + nrows > d.dims[0]) {
    d.dims[0] = row_offset + nrows;
    op.check(H5Dset_extent(d.ds.get(), d.dims.data()), "H5Dset_extent");
    d.space = op.own(H5Dget_space(d.ds.get()), H5Sclose, "H5Dget_space");
  }
  std::vector<hsize_t> start(d.dims.size(), 0), count = d.dims;
  start[0] = row_offset;
  count[0] = nrows;
  op.check(H5Sselect_hyperslab(d.space.get(), H5S_SELECT_SET, start.data(), nullptr,
                               count.data(), nullptr),
           "H5Sselect_hyperslab");
  Handle mem = op.own(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr),
                      H5Sclose, "H5Screate_simple");
  op.check(H5Dwrite(d.ds.get(), mem_type, mem.get(), d.space.get(), H5P_DEFAULT, rows),
           "H5Dwrite");
}
}  // namespace

void File::write_rows(const std::string& dset, std::size_t row_offset, const double* rows,
                      std::size_t nrows) {
  CVSID_FILE_GUARD(true);
  write_rows_impl(id_, Op{path_, norm(dset), ""}, row_offset, H5T_NATIVE_DOUBLE, rows, nrows);
}

void File::write_rows(const std::string& dset, std::size_t row_offset, const std::int64_t* rows,
                      std::size_t nrows) {
  CVSID_FILE_GUARD(true);
  write_rows_impl(id_, Op{path_, norm(dset), ""}, row_offset, H5T_NATIVE_INT64, rows, nrows);
}

// ---------------------------------------------------------------- groups and attributes

void File::create_group(const std::string& group) {
  CVSID_FILE_GUARD(true);
  const Op op{path_, norm(group), ""};
  if (link_exists(id_, op)) return;
  Handle lcpl = intermediate_lcpl(op);
  op.own(H5Gcreate2(id_, op.obj.c_str(), lcpl.get(), H5P_DEFAULT, H5P_DEFAULT), H5Gclose,
         "H5Gcreate2");
}

bool File::exists(const std::string& path) const {
  CVSID_FILE_GUARD(false);
  return link_exists(id_, Op{path_, norm(path), ""});
}

std::vector<std::string> File::list(const std::string& group) const {
  CVSID_FILE_GUARD(false);
  const Op op{path_, norm(group), ""};
  if (!link_exists(id_, op)) op.not_found("group");
  Handle g = op.own(H5Gopen2(id_, op.obj.c_str(), H5P_DEFAULT), H5Gclose, "H5Gopen2");
  H5G_info_t info;
  op.check(H5Gget_info(g.get(), &info), "H5Gget_info");
  // By index (not H5Literate, whose callback signature changed in 1.12); name order = sorted.
  std::vector<std::string> names;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t len = op.check(H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i,
                                                    nullptr, 0, H5P_DEFAULT),
                                 "H5Lget_name_by_idx");
    std::string name(static_cast<std::size_t>(len) + 1, '\0');
    op.check(H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, name.data(),
                                name.size(), H5P_DEFAULT),
             "H5Lget_name_by_idx");
    name.resize(static_cast<std::size_t>(len));
    names.push_back(std::move(name));
  }
  return names;
}

bool File::has_attr(const std::string& obj, const std::string& name) const {
  CVSID_FILE_GUARD(false);
  const Op op{path_, norm(obj), name};
  if (!link_exists(id_, op)) return false;
  return op.check(H5Aexists_by_name(id_, op.obj.c_str(), name.c_str(), H5P_DEFAULT),
                  "H5Aexists_by_name") > 0;
}

void File::write_attr_string(const std::string& obj, const std::string& name,
                             const std::string& v) {
  CVSID_FILE_GUARD(true);
  const Op op{path_, norm(obj), name};
  if (v.find('\0') != std::string::npos)
    throw std::invalid_argument(path_ + ": attribute '" + name + "': embedded NUL");
  Handle type = vlen_string(op);
  const char* p = v.c_str();
  write_attr(id_, op, type.get(), type.get(), &p);
}

void File::write_attr_double(const std::string& obj, const std::string& name, double v) {
  CVSID_FILE_GUARD(true);
  write_attr(id_, Op{path_, norm(obj), name}, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &v);
}

void File::write_attr_int(const std::string& obj, const std::string& name, std::int64_t v) {
  CVSID_FILE_GUARD(true);
  write_attr(id_, Op{path_, norm(obj), name}, H5T_STD_I64LE, H5T_NATIVE_INT64, &v);
}

std::string File::read_attr_string(const std::string& obj, const std::string& name) const {
  CVSID_FILE_GUARD(false);
  const Op op{path_, norm(obj), name};
  OpenAttr a = open_attr(id_, op);
  const hid_t attr = a.attr.get();
  return read_string_values(op, a.type.get(), a.space.get(), 1, [attr](hid_t mem, void* buf) {
           return H5Aread(attr, mem, buf);
         }).front();
}

double File::read_attr_double(const std::string& obj, const std::string& name) const {
  CVSID_FILE_GUARD(false);
  const Op op{path_, norm(obj), name};
  OpenAttr a = open_attr(id_, op);
  require_class(op, a.type.get(), {H5T_FLOAT, H5T_INTEGER}, "a number");
  double v = 0;
  op.check(H5Aread(a.attr.get(), H5T_NATIVE_DOUBLE, &v), "H5Aread");
  return v;
}

std::int64_t File::read_attr_int(const std::string& obj, const std::string& name) const {
  CVSID_FILE_GUARD(false);
  const Op op{path_, norm(obj), name};
  OpenAttr a = open_attr(id_, op);
  require_class(op, a.type.get(), {H5T_INTEGER}, "an integer");
  std::int64_t v = 0;
  op.check(H5Aread(a.attr.get(), H5T_NATIVE_INT64, &v), "H5Aread");
  return v;
}

#undef CVSID_FILE_GUARD

}  // namespace cvsid::results
