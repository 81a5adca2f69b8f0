#include "qshape/io/hdf5_io.hpp"

#include "qshape/kernels/build_info.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <functional>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <system_error>

#include "qshape/core/memory.hpp"

namespace qshape::h5 {

namespace fs = std::filesystem;

namespace {

// Switches off HDF5's automatic error-stack printing, once per process.
void silence_hdf5_errors() {
  // Per thread: a thread-safe HDF5 build keeps one error stack per thread.
  thread_local const bool silenced = [] { return H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr) >= 0; }();
  (void)silenced;
}

// Description of the innermost error on HDF5's stack ("" if none); clears the stack.
std::string hdf5_error_detail() {
  std::string detail;
  const H5E_walk2_t innermost = [](unsigned n, const H5E_error2_t* error, void* out) -> herr_t {
    if (n == 0 && error->desc != nullptr) *static_cast<std::string*>(out) = error->desc;
    return 0;
  };
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, innermost, &detail);
  H5Eclear2(H5E_DEFAULT);
  return detail;
}

// "'/obj' in '/file.h5'" for the object `id`.
std::string describe_id(hid_t id) {
  const ssize_t file_length = H5Fget_name(id, nullptr, 0);
  const ssize_t object_length = H5Iget_name(id, nullptr, 0);
  if (file_length < 0 || object_length < 0) return "(closed HDF5 object)";
  std::string file(static_cast<std::size_t>(file_length) + 1, '\0');
  std::string object(static_cast<std::size_t>(object_length) + 1, '\0');
  H5Fget_name(id, file.data(), file.size());
  H5Iget_name(id, object.data(), object.size());
  file.resize(static_cast<std::size_t>(file_length));
  object.resize(static_cast<std::size_t>(object_length));
  return "'" + object + "' in '" + file + "'";
}

// Throws "<where>: <what> (HDF5: <innermost error>)". The HDF5 detail is taken
// before `where` is described, since every API call clears the error stack.
[[noreturn]] void fail(hid_t where, const std::string& what) {
  const std::string detail = hdf5_error_detail();
  std::string message = describe_id(where) + ": " + what;
  if (!detail.empty()) message += " (HDF5: " + detail + ")";
  throw std::runtime_error(message);
}

// As fail(), for a file that is not open: "<what> '<path>': <problem>" (no ": " if `problem` is empty).
[[noreturn]] void fail_file(const std::string& what, const fs::path& path, const std::string& problem) {
  const std::string detail = hdf5_error_detail();
  std::string message = what + " '" + path.string() + "'" + (problem.empty() ? "" : ": " + problem);
  if (!detail.empty()) message += " (HDF5: " + detail + ")";
  throw std::runtime_error(message);
}

// The in-memory HDF5 type of T.
template <Element T>
hid_t native_type() {
  if constexpr (std::same_as<T, float>) return H5T_NATIVE_FLOAT;
  if constexpr (std::same_as<T, double>) return H5T_NATIVE_DOUBLE;
  if constexpr (std::same_as<T, std::int32_t>) return H5T_NATIVE_INT32;
  if constexpr (std::same_as<T, std::int64_t>) return H5T_NATIVE_INT64;
  if constexpr (std::same_as<T, std::uint8_t>) return H5T_NATIVE_UINT8;
  if constexpr (std::same_as<T, std::uint64_t>) return H5T_NATIVE_UINT64;
}

// Numpy-style name of a stored HDF5 type ("float32", "uint8", "string", ...).
std::string type_name(hid_t type) {
  const std::string bits = std::to_string(8 * H5Tget_size(type));
  switch (H5Tget_class(type)) {
    case H5T_INTEGER: return (H5Tget_sign(type) == H5T_SGN_NONE ? "uint" : "int") + bits;
    case H5T_FLOAT: return "float" + bits;
    case H5T_STRING: return "string";
    case H5T_COMPOUND: return "compound";
    case H5T_ENUM: return "enum";
    case H5T_ARRAY: return "array";
    case H5T_VLEN: return "vlen";
    case H5T_BITFIELD: return "bitfield";
    case H5T_OPAQUE: return "opaque";
    case H5T_REFERENCE: return "reference";
    default: return "unknown";
  }
}

// "(3, 4)", "(5,)", "()" as numpy prints shapes.
std::string shape_text(const Shape& shape) {
  std::string text = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) text += (i ? ", " : "") + std::to_string(shape[i]);
  return text + (shape.size() == 1 ? ",)" : ")");
}

// Number of elements of an array of `shape` (1 for a scalar).
std::size_t element_count(const Shape& shape) {
  return std::accumulate(shape.begin(), shape.end(), std::size_t{1}, std::multiplies<>());
}

// Dimensions of a dataspace; `owner` names the object in messages.
Shape space_shape(hid_t space, hid_t owner) {
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 0) fail(owner, "cannot read the dataspace");
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank));
  H5Sget_simple_extent_dims(space, dims.data(), nullptr);
  return Shape(dims.begin(), dims.end());
}

// A dataspace of fixed `shape`; scalar if `shape` is empty.
DataspaceHandle make_space(const Shape& shape) {
  const std::vector<hsize_t> dims(shape.begin(), shape.end());
  return DataspaceHandle(shape.empty() ? H5Screate(H5S_SCALAR)
                                       : H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr));
}

// Link creation properties that create missing intermediate groups.
PropertyListHandle intermediate_groups() {
  PropertyListHandle lcpl(H5Pcreate(H5P_LINK_CREATE));
  H5Pset_create_intermediate_group(lcpl.get(), 1);
  return lcpl;
}

// Object creation properties without modification times, so that equal
// content gives byte-identical files.
PropertyListHandle untimed(hid_t property_class) {
  PropertyListHandle ocpl(H5Pcreate(property_class));
  H5Pset_obj_track_times(ocpl.get(), 0);
  return ocpl;
}

// An attribute of `node`, opened; throws if missing.
AttributeHandle open_attr(const Node& node, std::string_view name) {
  const std::string key(name);
  if (!node.has_attr(key)) throw std::runtime_error(node.describe() + ": no attribute '" + key + "'");
  AttributeHandle attr(H5Aopen(node.id(), key.c_str(), H5P_DEFAULT));
  if (!attr) fail(node.id(), "cannot open attribute '" + key + "'");
  return attr;
}

// Creates attribute `name` of `type` and `shape` on `node` (replacing any) and writes `data`.
void write_attr(const Node& node, std::string_view name, hid_t type, const Shape& shape, const void* data) {
  const std::string key(name);
  if (node.has_attr(key) && H5Adelete(node.id(), key.c_str()) < 0)
    fail(node.id(), "cannot replace attribute '" + key + "'");
  const DataspaceHandle space = make_space(shape);
  const AttributeHandle attr(H5Acreate2(node.id(), key.c_str(), type, space.get(), H5P_DEFAULT, H5P_DEFAULT));
  if (!attr) fail(node.id(), "cannot create attribute '" + key + "'");
  if (element_count(shape) > 0 && H5Awrite(attr.get(), type, data) < 0)
    fail(node.id(), "cannot write attribute '" + key + "'");
}

// Reads the scalar or 1-D attribute `name` of `node` as int64 values (any
// integer type int64 holds exactly) or as double values (any float type).
template <class T>
  requires std::same_as<T, std::int64_t> || std::same_as<T, double>
std::vector<T> read_numeric_attr(const Node& node, std::string_view name) {
  const AttributeHandle attr = open_attr(node, name);
  const DatatypeHandle type(H5Aget_type(attr.get()));
  const H5T_class_t stored = H5Tget_class(type.get());
  const bool accepted = std::same_as<T, double>
                            ? stored == H5T_FLOAT
                            : stored == H5T_INTEGER &&
                                  (H5Tget_sign(type.get()) != H5T_SGN_NONE || H5Tget_size(type.get()) < 8);
  if (!accepted)
    throw std::runtime_error(node.describe() + ": attribute '" + std::string(name) + "' is " +
                             type_name(type.get()) + ", expected " +
                             (std::same_as<T, double> ? "a float" : "an integer (signed, or unsigned below 64 bits)"));
  const DataspaceHandle space(H5Aget_space(attr.get()));
  const Shape shape = space_shape(space.get(), node.id());
  if (shape.size() > 1)
    throw std::runtime_error(node.describe() + ": attribute '" + std::string(name) + "' has shape " +
                             shape_text(shape) + ", expected a scalar or 1-D array");
  // Element count from the dataspace itself: 0 for a null dataspace (h5py.Empty).
  const auto count = static_cast<std::size_t>(std::max<hssize_t>(H5Sget_simple_extent_npoints(space.get()), 0));
  check_claim({count}, sizeof(T), "attribute '" + std::string(name) + "' of " + node.describe());
  std::vector<T> values(count);
  if (!values.empty() && H5Aread(attr.get(), std::same_as<T, double> ? H5T_NATIVE_DOUBLE : H5T_NATIVE_INT64,
                                 values.data()) < 0)
    fail(node.id(), "cannot read attribute '" + std::string(name) + "'");
  return values;
}

// The single value of a scalar (or one-element) attribute.
template <class T>
T single(const Node& node, std::string_view name, std::vector<T> values) {
  if (values.size() != 1)
    throw std::runtime_error(node.describe() + ": attribute '" + std::string(name) + "' has " +
                             std::to_string(values.size()) + " elements, expected one");
  return values.front();
}

// Throws unless `dataset` stores elements of type T exactly.
template <Element T>
void check_dtype(const Dataset& dataset) {
  const DatatypeHandle type(H5Dget_type(dataset.id()));
  const hid_t native = native_type<T>();
  const bool same = H5Tget_class(type.get()) == H5Tget_class(native) &&
                    H5Tget_size(type.get()) == H5Tget_size(native) &&
                    (H5Tget_class(native) != H5T_INTEGER || H5Tget_sign(type.get()) == H5Tget_sign(native));
  if (!same)
    throw std::runtime_error("dataset " + dataset.describe() + " has dtype " + type_name(type.get()) +
                             ", expected " + std::string(dtype_name<T>()));
}

// Throws unless `dataset` is `rank`-dimensional; returns its shape.
Shape checked_rank(const Dataset& dataset, std::size_t rank) {
  Shape shape = dataset.shape();
  if (shape.size() != rank)
    throw std::runtime_error("dataset " + dataset.describe() + " has shape " + shape_text(shape) +
                             ", expected a " + std::to_string(rank) + "-D dataset");
  return shape;
}

// Flushes the file (or directory) at `path` to stable storage; returns 0 or the errno of the failure.
int fsync_path(const fs::path& path, int flags) {
  const int fd = ::open(path.c_str(), flags);
  if (fd < 0) return errno;
  const int error = ::fsync(fd) < 0 ? errno : 0;
  ::close(fd);
  return error;
}

}  // namespace

template <Element T>
std::string_view dtype_name() {
  if constexpr (std::same_as<T, float>) return "float32";
  if constexpr (std::same_as<T, double>) return "float64";
  if constexpr (std::same_as<T, std::int32_t>) return "int32";
  if constexpr (std::same_as<T, std::int64_t>) return "int64";
  if constexpr (std::same_as<T, std::uint8_t>) return "uint8";
  if constexpr (std::same_as<T, std::uint64_t>) return "uint64";
}

// ---- Node -------------------------------------------------------------------

std::string Node::describe() const { return describe_id(id()); }

bool Node::has_attr(std::string_view name) const {
  const htri_t exists = H5Aexists(id(), std::string(name).c_str());
  if (exists < 0) fail(id(), "cannot look up attribute '" + std::string(name) + "'");
  return exists > 0;
}

std::vector<std::string> Node::attr_names() const {
  std::vector<std::string> names;
  const auto collect = [](hid_t, const char* name, const H5A_info_t*, void* out) -> herr_t {
    static_cast<std::vector<std::string>*>(out)->emplace_back(name);
    return 0;
  };
  hsize_t index = 0;
  if (H5Aiterate2(id(), H5_INDEX_NAME, H5_ITER_INC, &index, collect, &names) < 0)
    fail(id(), "cannot list attributes");
  return names;
}

std::pair<std::string, std::size_t> Node::attr_type(std::string_view name) const {
  const AttributeHandle attr = open_attr(*this, name);
  const DatatypeHandle type(H5Aget_type(attr.get()));
  const DataspaceHandle space(H5Aget_space(attr.get()));
  return {type_name(type.get()), static_cast<std::size_t>(H5Sget_simple_extent_npoints(space.get()))};
}

void Node::set_attr_string(std::string_view name, std::string_view value) const {
  const DatatypeHandle type(H5Tcopy(H5T_C_S1));
  H5Tset_size(type.get(), H5T_VARIABLE);
  H5Tset_cset(type.get(), H5T_CSET_UTF8);
  const std::string text(value);
  const char* data = text.c_str();
  write_attr(*this, name, type.get(), {}, &data);
}

void Node::set_attr_int(std::string_view name, std::int64_t value) const {
  write_attr(*this, name, H5T_NATIVE_INT64, {}, &value);
}

void Node::set_attr_double(std::string_view name, double value) const {
  write_attr(*this, name, H5T_NATIVE_DOUBLE, {}, &value);
}

void Node::set_attr_ints(std::string_view name, std::span<const std::int64_t> values) const {
  write_attr(*this, name, H5T_NATIVE_INT64, {values.size()}, values.data());
}

void Node::set_attr_doubles(std::string_view name, std::span<const double> values) const {
  write_attr(*this, name, H5T_NATIVE_DOUBLE, {values.size()}, values.data());
}

std::string Node::attr_string(std::string_view name) const {
  const AttributeHandle attr = open_attr(*this, name);
  const DatatypeHandle type(H5Aget_type(attr.get()));
  const std::string key(name);
  if (H5Tget_class(type.get()) != H5T_STRING)
    throw std::runtime_error(describe() + ": attribute '" + key + "' is " + type_name(type.get()) +
                             ", expected a string");
  const DataspaceHandle space(H5Aget_space(attr.get()));
  if (H5Sget_simple_extent_npoints(space.get()) != 1)
    throw std::runtime_error(describe() + ": attribute '" + key + "' has shape " +
                             shape_text(space_shape(space.get(), id())) + ", expected a single string");
  if (H5Tis_variable_str(type.get()) > 0) {
    const DatatypeHandle memory(H5Tcopy(H5T_C_S1));
    H5Tset_size(memory.get(), H5T_VARIABLE);
    H5Tset_cset(memory.get(), H5Tget_cset(type.get()));
    char* data = nullptr;
    if (H5Aread(attr.get(), memory.get(), &data) < 0) fail(id(), "cannot read attribute '" + key + "'");
    std::string text = data != nullptr ? data : "";
    H5free_memory(data);
    return text;
  }
  std::string text(H5Tget_size(type.get()), '\0');
  if (H5Aread(attr.get(), type.get(), text.data()) < 0) fail(id(), "cannot read attribute '" + key + "'");
  text.resize(std::strlen(text.c_str()));
  if (H5Tget_strpad(type.get()) == H5T_STR_SPACEPAD) text.erase(text.find_last_not_of(' ') + 1);
  return text;
}

std::int64_t Node::attr_int(std::string_view name) const { return single(*this, name, attr_ints(name)); }

double Node::attr_double(std::string_view name) const { return single(*this, name, attr_doubles(name)); }

std::vector<std::int64_t> Node::attr_ints(std::string_view name) const {
  return read_numeric_attr<std::int64_t>(*this, name);
}

std::vector<double> Node::attr_doubles(std::string_view name) const {
  return read_numeric_attr<double>(*this, name);
}

void check_claim(const Shape& shape, std::size_t element_size, const std::string& what) {
  double bytes = static_cast<double>(element_size);  // in double: a claimed shape may overflow 64 bits
  for (const auto d : shape) bytes *= static_cast<double>(d);
  constexpr auto kMax = std::numeric_limits<std::uint64_t>::max();
  check_claimed_bytes(bytes >= static_cast<double>(kMax) ? kMax : static_cast<std::uint64_t>(bytes), what);
}

// ---- Dataset ------------------------------------------------------------------

Shape Dataset::shape() const {
  const DataspaceHandle space(H5Dget_space(id()));
  if (!space) fail(id(), "cannot read the dataspace");
  return space_shape(space.get(), id());
}

std::string Dataset::dtype() const {
  const DatatypeHandle type(H5Dget_type(id()));
  if (!type) fail(id(), "cannot read the datatype");
  return type_name(type.get());
}

template <Element T>
void Dataset::read(std::span<T> out, const Shape& expected) const {
  check_dtype<T>(*this);
  const Shape found = shape();
  if (found != expected)
    throw std::runtime_error("dataset " + describe() + " has shape " + shape_text(found) + ", expected " +
                             shape_text(expected));
  if (out.size() != element_count(expected))
    throw std::invalid_argument("dataset " + describe() + ": output holds " + std::to_string(out.size()) +
                                " values, shape " + shape_text(expected) + " needs " +
                                std::to_string(element_count(expected)));
  if (!out.empty() && H5Dread(id(), native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    fail(id(), "cannot read the dataset");
}

// ---- Group --------------------------------------------------------------------

Group Group::create_group(std::string_view path) const {
  const std::string key(path);
  if (exists(key)) throw std::runtime_error(describe() + ": cannot create group '" + key + "': it exists");
  const PropertyListHandle lcpl = intermediate_groups();
  const PropertyListHandle gcpl = untimed(H5P_GROUP_CREATE);
  ObjectHandle group(H5Gcreate2(id(), key.c_str(), lcpl.get(), gcpl.get(), H5P_DEFAULT));
  if (!group) fail(id(), "cannot create group '" + key + "'");
  return Group(std::move(group));
}

bool Group::exists(std::string_view path) const {
  // H5Lexists needs every intermediate link to exist, so test each prefix.
  for (std::size_t end = path.find('/', 1);; end = path.find('/', end + 1)) {
    const std::string prefix(path.substr(0, end));
    if (!prefix.empty() && prefix.back() != '/' && H5Lexists(id(), prefix.c_str(), H5P_DEFAULT) <= 0) {
      H5Eclear2(H5E_DEFAULT);
      return false;
    }
    if (end == std::string_view::npos) return !path.empty();
  }
}

namespace {

// Opens the object at `path` under `group` and checks it is of `type`.
ObjectHandle open_object(const Group& group, std::string_view path, H5I_type_t type, const char* kind) {
  const std::string key(path);
  if (!group.exists(key)) throw std::runtime_error(group.describe() + ": no " + kind + " '" + key + "'");
  ObjectHandle object(H5Oopen(group.id(), key.c_str(), H5P_DEFAULT));
  if (!object) fail(group.id(), std::string("cannot open ") + kind + " '" + key + "'");
  const H5I_type_t found = H5Iget_type(object.get());
  if (found != type)
    throw std::runtime_error(group.describe() + ": '" + key + "' is a " +
                             (found == H5I_GROUP ? "group" : found == H5I_DATASET ? "dataset" : "named datatype") +
                             ", not a " + kind);
  return object;
}

}  // namespace

Group Group::open_group(std::string_view path) const { return Group(open_object(*this, path, H5I_GROUP, "group")); }

bool Group::is_group(std::string_view path) const {
  if (!exists(path)) return false;
  const ObjectHandle object(H5Oopen(id(), std::string(path).c_str(), H5P_DEFAULT));
  return object && H5Iget_type(object.get()) == H5I_GROUP;
}

std::vector<std::string> Group::children() const {
  std::vector<std::string> names;
  const H5L_iterate_t collect = [](hid_t, const char* name, const H5L_info_t*, void* out) -> herr_t {
    static_cast<std::vector<std::string>*>(out)->emplace_back(name);
    return 0;
  };
  if (H5Literate(id(), H5_INDEX_NAME, H5_ITER_INC, nullptr, collect, &names) < 0)
    fail(id(), "cannot list the members");
  return names;
}

namespace {

// Creates dataset `name` of `type` and `shape` under `group` and writes `data` (row-major).
ObjectHandle create_dataset(const Group& group, std::string_view name, hid_t type, const Shape& shape,
                            const void* data) {
  const std::string key(name);
  if (group.exists(key))
    throw std::runtime_error(group.describe() + ": cannot create dataset '" + key + "': it exists");
  const DataspaceHandle space = make_space(shape);
  const PropertyListHandle lcpl = intermediate_groups();
  const PropertyListHandle dcpl = untimed(H5P_DATASET_CREATE);
  ObjectHandle dataset(H5Dcreate2(group.id(), key.c_str(), type, space.get(), lcpl.get(), dcpl.get(), H5P_DEFAULT));
  if (!dataset) fail(group.id(), "cannot create dataset '" + key + "' of shape " + shape_text(shape));
  if (element_count(shape) > 0 && H5Dwrite(dataset.get(), type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
    fail(dataset.get(), "cannot write the dataset");
  return dataset;
}

}  // namespace

template <Element T>
Dataset Group::write(std::string_view name, std::span<const T> values) const {
  return Dataset(create_dataset(*this, name, native_type<T>(), {values.size()}, values.data()));
}

template <Element T>
Dataset Group::write(std::string_view name, std::span<const T> values, std::size_t rows, std::size_t cols) const {
  if (values.size() != rows * cols)
    throw std::invalid_argument(describe() + ": dataset '" + std::string(name) + "' of shape " +
                                shape_text({rows, cols}) + " needs " + std::to_string(rows * cols) +
                                " values, got " + std::to_string(values.size()));
  return Dataset(create_dataset(*this, name, native_type<T>(), {rows, cols}, values.data()));
}

Dataset Group::open_dataset(std::string_view path) const {
  return Dataset(open_object(*this, path, H5I_DATASET, "dataset"));
}

template <Element T>
std::vector<T> Group::read_1d(std::string_view path) const {
  const Dataset dataset = open_dataset(path);
  const Shape shape = checked_rank(dataset, 1);
  check_claim(shape, sizeof(T), "dataset " + dataset.describe());
  std::vector<T> values(shape[0]);
  dataset.read(std::span<T>(values), shape);
  return values;
}

template <Element T>
Array2D<T> Group::read_2d(std::string_view path) const {
  const Dataset dataset = open_dataset(path);
  const Shape shape = checked_rank(dataset, 2);
  check_claim(shape, sizeof(T), "dataset " + dataset.describe());
  Array2D<T> array{shape[0], shape[1], std::vector<T>(shape[0] * shape[1])};
  dataset.read(std::span<T>(array.values), shape);
  return array;
}

template <Element T>
void Group::read_into(std::string_view path, std::span<T> out, const Shape& expected) const {
  open_dataset(path).read(out, expected);
}

// ---- File -----------------------------------------------------------------------

File File::open(const fs::path& path) {
  silence_hdf5_errors();
  const char* what = "cannot open HDF5 file";
  std::error_code error;
  if (fs::is_directory(path, error)) fail_file(what, path, "it is a directory");
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) fail_file(what, path, std::strerror(errno));
  ::close(fd);
#if H5_VERSION_GE(1, 12, 0)
  const htri_t signature = H5Fis_accessible(path.c_str(), H5P_DEFAULT);
#else
  const htri_t signature = H5Fis_hdf5(path.c_str());
#endif
  if (signature < 0) fail_file(what, path, "cannot check for the HDF5 signature");
  if (signature == 0)
    fail_file(what, path, "not an HDF5 file (no HDF5 signature; " + std::to_string(fs::file_size(path, error)) +
                              " bytes)");
  FileHandle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT));
  if (!file) fail_file(what, path, "the HDF5 file is truncated or corrupt");
  return File(path, std::move(file));
}

Group File::root() const {
  ObjectHandle group(H5Gopen2(handle_.get(), "/", H5P_DEFAULT));
  if (!group) fail_file("cannot open the root group of", path_, "");
  return Group(std::move(group));
}

// ---- AtomicFileWriter ---------------------------------------------------------

namespace {

// Writes all of `bytes` to `fd`; returns 0 or the errno of the failure.
int write_all(int fd, const std::vector<char>& bytes) {
  std::size_t written = 0;
  while (written < bytes.size()) {
    const ssize_t n = ::write(fd, bytes.data() + written, bytes.size() - written);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) return errno;
    if (n == 0) return EIO;
    written += static_cast<std::size_t>(n);
  }
  return 0;
}

}  // namespace

AtomicFileWriter::AtomicFileWriter(fs::path path) : path_(std::move(path)) {
  silence_hdf5_errors();
  temp_path_ = path_;
  temp_path_ += ".tmp." + std::to_string(::getpid());
  const fs::path directory = path_.parent_path().empty() ? fs::path(".") : path_.parent_path();
  std::error_code error;
  if (!fs::is_directory(directory, error))
    fail_file("cannot write HDF5 file", path_, "directory '" + directory.string() + "' does not exist");
  fd_ = ::open(temp_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd_ < 0) {
    const int saved = errno;
    fail_file("cannot create", temp_path_, std::string(std::strerror(saved)) + " (writing '" + path_.string() + "')");
  }
  // The file is built in memory (the core driver, no backing store) and
  // written out by commit() alone: a full disk or a file-size limit is then
  // one error of ours, never a failed write inside HDF5, which would leave
  // the library holding objects it cannot close. Strong close degree:
  // closing the file closes every object opened in it.
  const PropertyListHandle fapl(H5Pcreate(H5P_FILE_ACCESS));
  H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_STRONG);
  H5Pset_fapl_core(fapl.get(), std::size_t{1} << 20, 0);
  const PropertyListHandle fcpl = untimed(H5P_FILE_CREATE);
  handle_ = FileHandle(H5Fcreate(temp_path_.c_str(), H5F_ACC_TRUNC, fcpl.get(), fapl.get()));
  if (!handle_) {
    discard();
    fail_file("cannot create HDF5 file", temp_path_, "for '" + path_.string() + "'");
  }
  write_provenance(root());
}

AtomicFileWriter::AtomicFileWriter(AtomicFileWriter&& other) noexcept
    : path_(std::move(other.path_)),
      temp_path_(std::exchange(other.temp_path_, {})),
      handle_(std::move(other.handle_)),
      fd_(std::exchange(other.fd_, -1)),
      committed_(other.committed_) {}

AtomicFileWriter::~AtomicFileWriter() {
  if (!committed_) discard();
}

void AtomicFileWriter::discard() noexcept {
  handle_.reset();
  if (fd_ >= 0) ::close(fd_);
  fd_ = -1;
  if (!temp_path_.empty()) ::unlink(temp_path_.c_str());
}

Group AtomicFileWriter::root() const {
  if (!handle_) throw std::logic_error("HDF5 file '" + path_.string() + "' is already committed");
  ObjectHandle group(H5Gopen2(handle_.get(), "/", H5P_DEFAULT));
  if (!group) fail_file("cannot open the root group of", temp_path_, "");
  return Group(std::move(group));
}

void AtomicFileWriter::commit() {
  if (!handle_) throw std::logic_error("HDF5 file '" + path_.string() + "' is already committed");
  // The image of the complete file: only a flush puts the cached metadata in it.
  if (H5Fflush(handle_.get(), H5F_SCOPE_GLOBAL) < 0) fail_file("cannot finish HDF5 file", path_, "");
  const ssize_t size = H5Fget_file_image(handle_.get(), nullptr, 0);
  if (size < 0) fail_file("cannot finish HDF5 file", path_, "");
  std::vector<char> image(static_cast<std::size_t>(size));
  if (H5Fget_file_image(handle_.get(), image.data(), image.size()) != size)
    fail_file("cannot finish HDF5 file", path_, "");
  handle_.reset();
  const auto failed = [&](const char* what, int error) {
    discard();
    throw std::runtime_error("cannot write '" + path_.string() + "': " + what + " '" + temp_path_.string() +
                             "' failed: " + std::strerror(error) + " (" + std::to_string(image.size()) +
                             " bytes; any previous file is unchanged)");
  };
  if (const int error = write_all(fd_, image)) failed("writing", error);
  if (::fsync(fd_) != 0) failed("fsync of", errno);
  const int fd = std::exchange(fd_, -1);
  if (::close(fd) != 0) failed("closing", errno);
  if (::rename(temp_path_.c_str(), path_.c_str()) != 0) failed("renaming", errno);
  committed_ = true;
  // Make the rename itself durable; best effort, as some filesystems cannot fsync a directory.
  const fs::path directory = path_.parent_path().empty() ? fs::path(".") : path_.parent_path();
  fsync_path(directory, O_RDONLY | O_DIRECTORY);
}

// ---- Schema ---------------------------------------------------------------------

void write_provenance(const Node& node) {
  for (const auto& [name, value] : build_info_fields()) node.set_attr_string(name, value);
}

void write_format(const Node& node, std::string_view format, std::int64_t version) {
  node.set_attr_string("qshape_format", format);
  node.set_attr_int("qshape_format_version", version);
}

std::int64_t check_format(const Node& node, std::string_view format, std::int64_t min_version,
                          std::int64_t max_version) {
  const std::string wanted(format);
  if (!node.has_attr("qshape_format"))
    throw std::runtime_error(node.describe() + " is not " + wanted +
                             " data: it has no qshape_format attribute (a foreign file?)");
  const std::string found = node.attr_string("qshape_format");
  if (found != wanted)
    throw std::runtime_error(node.describe() + " holds '" + found + "' data, expected '" + wanted + "'");
  if (!node.has_attr("qshape_format_version"))
    throw std::runtime_error(node.describe() + " is " + wanted + " data without a qshape_format_version attribute");
  const std::int64_t version = node.attr_int("qshape_format_version");
  const std::string supported = min_version == max_version
                                    ? "version " + std::to_string(min_version)
                                    : "versions " + std::to_string(min_version) + " to " + std::to_string(max_version);
  if (version > max_version)
    throw std::runtime_error(node.describe() + " is " + wanted + " version " + std::to_string(version) +
                             ", newer than this qshape reads (" + supported + "); use a newer qshape");
  if (version < min_version)
    throw std::runtime_error(node.describe() + " is " + wanted + " version " + std::to_string(version) +
                             ", older than this qshape reads (" + supported + ")");
  return version;
}

// ---- Instantiations for every Element type ---------------------------------------

#define QSHAPE_H5_INSTANTIATE(T)                                                                         \
  template std::string_view dtype_name<T>();                                                             \
  template void Dataset::read<T>(std::span<T>, const Shape&) const;                                      \
  template Dataset Group::write<T>(std::string_view, std::span<const T>) const;                          \
  template Dataset Group::write<T>(std::string_view, std::span<const T>, std::size_t, std::size_t) const; \
  template std::vector<T> Group::read_1d<T>(std::string_view) const;                                     \
  template Array2D<T> Group::read_2d<T>(std::string_view) const;                                         \
  template void Group::read_into<T>(std::string_view, std::span<T>, const Shape&) const;
QSHAPE_H5_INSTANTIATE(float)
QSHAPE_H5_INSTANTIATE(double)
QSHAPE_H5_INSTANTIATE(std::int32_t)
QSHAPE_H5_INSTANTIATE(std::int64_t)
QSHAPE_H5_INSTANTIATE(std::uint8_t)
QSHAPE_H5_INSTANTIATE(std::uint64_t)
#undef QSHAPE_H5_INSTANTIATE

}  // namespace qshape::h5
