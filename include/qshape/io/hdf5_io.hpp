// A small, safe layer over the HDF5 C API for run files, checkpoints, replay
// buffers and Z datasets.
//
// - Every identifier is owned by a move-only RAII handle; nothing leaks on an
//   exception.
// - Files are written through AtomicFileWriter (a temporary name, renamed on
//   commit), so a crash never leaves a corrupt file at the final path; every
//   file's root records the build that wrote it (write_provenance).
// - Errors are std::runtime_error naming the file, the object and the problem;
//   HDF5's own error-stack printing is switched off (its innermost message is
//   appended to ours instead).
// - Reads are strict: the stored dtype and shape must be exactly the expected
//   ones, nothing is converted silently.
//
// Layout convention for 2-D data: HDF5 (and numpy) store 2-D datasets row-major.
// Our batches are Eigen column-major matrices of shape features x batch, whose
// memory is one contiguous column per sample; they are written unchanged as
// datasets of shape (batch, features), so row i of the dataset is sample i and
// h5py reads `data[i, k]` = feature k of sample i. Environment batches stored
// feature-major (obs[k * n + i]) are (features, n) datasets.
//
// HDF5 is not thread-safe (Debian's serial build): use it from one thread.
#pragma once

#include <hdf5.h>

#include <concepts>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace qshape::h5 {

// Owning HDF5 identifier released with `Close`; move-only.
template <herr_t (*Close)(hid_t)>
class Handle {
 public:
  Handle() = default;
  // Takes ownership of `id` (H5I_INVALID_HID or a negative value means empty).
  explicit Handle(hid_t id) : id_(id < 0 ? H5I_INVALID_HID : id) {}
  Handle(Handle&& other) noexcept : id_(std::exchange(other.id_, H5I_INVALID_HID)) {}
  Handle& operator=(Handle&& other) noexcept {
    if (this != &other) {
      reset();
      id_ = std::exchange(other.id_, H5I_INVALID_HID);
    }
    return *this;
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() { reset(); }

  // The raw identifier (still owned by this handle).
  hid_t get() const { return id_; }
  // True if an identifier is held.
  explicit operator bool() const { return id_ >= 0; }
  // Closes the identifier now. An id that is no longer valid (a group of a
  // file AtomicFileWriter::commit() closed) is left alone: closing it would
  // push an error onto HDF5's stack, which a worker thread then leaks.
  void reset() {
    if (id_ >= 0 && H5Iis_valid(id_) > 0) Close(id_);
    id_ = H5I_INVALID_HID;
  }
  // Gives up ownership: returns the identifier, which the caller must close.
  hid_t release() { return std::exchange(id_, H5I_INVALID_HID); }

 private:
  hid_t id_ = H5I_INVALID_HID;
};

using FileHandle = Handle<H5Fclose>;
using ObjectHandle = Handle<H5Oclose>;  // groups and datasets
using DataspaceHandle = Handle<H5Sclose>;
using AttributeHandle = Handle<H5Aclose>;
using DatatypeHandle = Handle<H5Tclose>;
using PropertyListHandle = Handle<H5Pclose>;

// Element types of our datasets.
template <class T>
concept Element = std::same_as<T, float> || std::same_as<T, double> || std::same_as<T, std::int32_t> ||
                  std::same_as<T, std::int64_t> || std::same_as<T, std::uint8_t> || std::same_as<T, std::uint64_t>;

// Dimensions of a dataset, outermost first (row-major).
using Shape = std::vector<std::size_t>;

// Throws if an array of `shape` with elements of `element_size` bytes, a size
// `what` (a dataset, an attribute) claims, would not fit in the memory left
// (check_claimed_bytes, qshape/core/memory.hpp); readers call it before they allocate.
void check_claim(const Shape& shape, std::size_t element_size, const std::string& what);

// Numpy-style name of an element type ("float32", "int64", ...).
template <Element T>
std::string_view dtype_name();

// A 2-D dataset read back: rows x cols values, row-major.
template <Element T>
struct Array2D {
  std::size_t rows = 0;
  std::size_t cols = 0;
  std::vector<T> values;  // [rows x cols], row-major
};

// An HDF5 object that carries attributes: a group (or a file root) or a dataset.
class Node {
 public:
  // The raw identifier (owned by this node).
  hid_t id() const { return handle_.get(); }
  // "/path/in/file in /path/of/file.h5", for messages.
  std::string describe() const;

  // True if the attribute `name` exists.
  bool has_attr(std::string_view name) const;
  // Names of the attributes, sorted by name.
  std::vector<std::string> attr_names() const;
  // Numpy-style name of attribute `name`'s stored element type ("string", "int64", "float64", ...) and
  // its element count (1 for a scalar).
  std::pair<std::string, std::size_t> attr_type(std::string_view name) const;
  // Writes (or replaces) a scalar variable-length UTF-8 string attribute; h5py reads it as str.
  void set_attr_string(std::string_view name, std::string_view value) const;
  // Writes (or replaces) a scalar int64 attribute.
  void set_attr_int(std::string_view name, std::int64_t value) const;
  // Writes (or replaces) a scalar float64 attribute.
  void set_attr_double(std::string_view name, double value) const;
  // Writes (or replaces) a 1-D int64 attribute of values.size() elements.
  void set_attr_ints(std::string_view name, std::span<const std::int64_t> values) const;
  // Writes (or replaces) a 1-D float64 attribute of values.size() elements.
  void set_attr_doubles(std::string_view name, std::span<const double> values) const;

  // Reads a scalar string attribute (variable-length or fixed-length).
  std::string attr_string(std::string_view name) const;
  // Reads a scalar integer attribute (any signed type, or unsigned narrower than 64 bits).
  std::int64_t attr_int(std::string_view name) const;
  // Reads a scalar floating-point attribute (float32 or float64).
  double attr_double(std::string_view name) const;
  // Reads a 1-D (or scalar, as one element) integer attribute.
  std::vector<std::int64_t> attr_ints(std::string_view name) const;
  // Reads a 1-D (or scalar, as one element) floating-point attribute.
  std::vector<double> attr_doubles(std::string_view name) const;

 protected:
  explicit Node(ObjectHandle handle) : handle_(std::move(handle)) {}

 private:
  ObjectHandle handle_;
};

// An open dataset.
class Dataset : public Node {
 public:
  // Current dimensions; {} for a scalar dataset.
  Shape shape() const;
  // Numpy-style description of the stored element type ("float32", "string", ...).
  std::string dtype() const;
  // Reads the whole dataset into `out`; throws unless the dtype is T and the shape is `expected`
  // (out.size() must be the product of `expected`).
  template <Element T>
  void read(std::span<T> out, const Shape& expected) const;

 private:
  friend class Group;
  explicit Dataset(ObjectHandle handle) : Node(std::move(handle)) {}
};

// An open group; a file's root is a group too.
class Group : public Node {
 public:
  // Creates the group at relative `path` ("a/b/c"), with missing intermediate groups; throws if it exists.
  Group create_group(std::string_view path) const;
  // Opens the existing group at relative `path`; throws if missing or not a group.
  Group open_group(std::string_view path) const;
  // True if an object exists at relative `path` (every intermediate must exist too).
  bool exists(std::string_view path) const;
  // True if relative `path` exists and is a group.
  bool is_group(std::string_view path) const;
  // Names of the direct members (groups and datasets), sorted by name.
  std::vector<std::string> children() const;

  // Writes a new 1-D dataset of values.size() elements; throws if `name` exists.
  template <Element T>
  Dataset write(std::string_view name, std::span<const T> values) const;
  // Writes a new 2-D dataset of shape (rows, cols) from row-major `values`
  // (values.size() must be rows * cols; rows or cols may be 0).
  template <Element T>
  Dataset write(std::string_view name, std::span<const T> values, std::size_t rows, std::size_t cols) const;

  // Opens the existing dataset at relative `path`; throws if missing or not a dataset.
  Dataset open_dataset(std::string_view path) const;
  // Reads a 1-D dataset of element type T (any length).
  template <Element T>
  std::vector<T> read_1d(std::string_view path) const;
  // Reads a 2-D dataset of element type T (any shape).
  template <Element T>
  Array2D<T> read_2d(std::string_view path) const;
  // Reads a dataset of element type T and shape exactly `expected` into `out`.
  template <Element T>
  void read_into(std::string_view path, std::span<T> out, const Shape& expected) const;

 private:
  friend class File;
  friend class AtomicFileWriter;
  explicit Group(ObjectHandle handle) : Node(std::move(handle)) {}
};

// An HDF5 file open for reading.
class File {
 public:
  // Opens `path` read-only; throws naming the path if it is missing, not a
  // regular file, not HDF5 (no signature), or truncated/corrupt.
  static File open(const std::filesystem::path& path);

  // The root group "/".
  Group root() const;
  const std::filesystem::path& path() const { return path_; }

 private:
  File(std::filesystem::path path, FileHandle handle) : path_(std::move(path)), handle_(std::move(handle)) {}
  std::filesystem::path path_;
  FileHandle handle_;
};

// Writes a new HDF5 file atomically: the file is built in memory, and
// commit() writes it to `<path>.tmp.<pid>`, fsyncs it and renames it to
// `<path>` (replacing any existing file). A failed write (a full disk, a
// file-size limit: ignore SIGXFSZ to get EFBIG) throws one message naming the
// file and the cause and removes the temporary. Destroyed without commit(),
// it removes the temporary, so the final path only ever holds a complete file.
class AtomicFileWriter {
 public:
  // Creates (truncating) the temporary next to `path`; the directory must
  // exist. Nothing is left behind if that fails.
  explicit AtomicFileWriter(std::filesystem::path path);
  AtomicFileWriter(AtomicFileWriter&& other) noexcept;
  AtomicFileWriter& operator=(AtomicFileWriter&&) = delete;
  AtomicFileWriter(const AtomicFileWriter&) = delete;
  AtomicFileWriter& operator=(const AtomicFileWriter&) = delete;
  // Closes and removes the temporary unless committed.
  ~AtomicFileWriter();

  // The root group of the file being written; throws after commit().
  Group root() const;
  // Publishes the file at the final path. Every group, dataset and attribute
  // opened in it is closed too (their handles become invalid). On failure
  // the temporary is removed and the writer cannot be committed again.
  void commit();

  const std::filesystem::path& path() const { return path_; }
  const std::filesystem::path& temp_path() const { return temp_path_; }
  bool committed() const { return committed_; }

 private:
  std::filesystem::path path_;
  void discard() noexcept;  // closes the file, removes the temporary
  std::filesystem::path temp_path_;
  FileHandle handle_;
  int fd_ = -1;  // the temporary, open for writing
  bool committed_ = false;
};

// Records which build of qshape wrote the file on `node` (a file's root):
// string attributes qshape_version, qshape_git_commit, qshape_compiler,
// qshape_compile_flags, qshape_kernel_target, qshape_isa_features
// (kernels/build_info.hpp). AtomicFileWriter writes them on every file's root.
void write_provenance(const Node& node);

// Marks `node` as holding data of `format` ("qshape-replay", ...) at `version`:
// attributes qshape_format (string) and qshape_format_version (int64).
void write_format(const Node& node, std::string_view format, std::int64_t version);

// Throws unless `node` is marked with `format` at a version in
// [min_version, max_version]; returns the stored version. The message says
// whether the data is foreign (no or another format), newer or older.
std::int64_t check_format(const Node& node, std::string_view format, std::int64_t min_version,
                          std::int64_t max_version);

}  // namespace qshape::h5
