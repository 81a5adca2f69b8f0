// read_tidy_results / write_tidy_csv: a results file as the two tables of
// qshape.read_results (python/qshape/results.py), column for column.
#include "qshape/experiment/tidy_results.hpp"

#include <algorithm>
#include <array>
#include <map>
#include <stdexcept>
#include <tuple>

#include "csv.hpp"
#include "qshape/experiment/experiment_config.hpp"
#include "qshape/experiment/results_file.hpp"
#include "qshape/io/hdf5_io.hpp"
#include "qshape/transfer/method.hpp"

namespace qshape {

namespace {

const std::vector<std::string> kRunColumns{"run",    "run_id",      "cell",       "role",
                                           "algo",   "source_task", "target_task", "method",
                                           "base_method", "potential", "terminal_potential", "seed",
                                           "task",   "status",      "message",    "episodes"};
const std::vector<std::string> kCurveColumns{"run_id", "cell",   "algo",     "source_task", "target_task", "method",
                                             "potential", "seed", "episode", "end_step",    "return",      "length"};

using Cell = std::tuple<std::string, std::string, std::string>;  // algo, source_task, target_task

// cell name -> (algo, source_task, target_task): /summary/<cell>'s attributes, else the grid's cells.
std::map<std::string, Cell> cells_of(const h5::Group& root) {
  std::map<std::string, Cell> cells;
  if (root.is_group("summary")) {
    const h5::Group summary = root.open_group("summary");
    for (const std::string& name : summary.children()) {
      if (!summary.is_group(name)) continue;
      const h5::Group g = summary.open_group(name);
      if (g.has_attr("algo") && g.has_attr("source_task") && g.has_attr("target_task"))
        cells[name] = {g.attr_string("algo"), g.attr_string("source_task"), g.attr_string("target_task")};
    }
  }
  if (root.has_attr("grid_config")) {
    try {
      for (const CellSpec& cell : parse_grid_config(root.attr_string("grid_config"), "grid_config").cells)
        cells.emplace(cell.name, Cell{algo_name(cell.algo), cell.source_task, cell.target_task});
    } catch (const std::exception&) {
      // A grid this build cannot parse describes no cells; /summary may still.
    }
  }
  return cells;
}

// Adds the cells `cells` lacks from their runs' attributes: algo and source_task, and target_task the task of the
// cell's first target run ("" if it has none).
void add_cells_from_runs(const h5::Group& runs, std::size_t count, std::map<std::string, Cell>& cells) {
  std::map<std::string, Cell> found;
  for (std::size_t i = 0; i < count; ++i) {
    const h5::Group g = runs.open_group(std::to_string(i));
    if (!g.has_attr("cell") || !g.has_attr("algo") || !g.has_attr("source_task") || !g.has_attr("task")) continue;
    const std::string cell = g.attr_string("cell");
    if (cells.count(cell)) continue;
    auto [it, added] = found.try_emplace(cell, Cell{g.attr_string("algo"), g.attr_string("source_task"), ""});
    if (std::get<2>(it->second).empty() && g.has_attr("role") && g.attr_string("role") == "target")
      std::get<2>(it->second) = g.attr_string("task");
  }
  cells.merge(found);
}

// An attribute of a run as a CSV field: text, a decimal integer or a real.
std::string attribute_field(const h5::Group& g, const std::string& name) {
  const auto [type, count] = g.attr_type(name);
  if (count == 1 && type == "string") return g.attr_string(name);
  if (count == 1 && type.rfind("int", 0) == 0) return std::to_string(g.attr_int(name));
  if (count == 1 && type.rfind("float", 0) == 0) return csv::real(g.attr_double(name));
  throw std::runtime_error(g.describe() + ": attribute '" + name + "' is " + type + " of " + std::to_string(count) +
                           " elements, not a single string or number");
}

// (base method, potential, terminal potential, direct optimizer) of a label, as write_method_attributes stores
// them ("" where none applies).
std::array<std::string, 4> method_parts(const std::string& label) {
  if (label == "source") return {"source", "", "", ""};
  const MethodSpec m = parse_method(label);
  return {method_name(m.method), m.uses_shaping() ? potential_name(m.potential) : "",
          m.uses_shaping() ? terminal_potential_name(m.terminal) : "", m.uses_source_weights() ? "fresh" : ""};
}

}  // namespace

TidyResults read_tidy_results(const std::string& path) {
  const h5::File file = h5::File::open(path);
  const h5::Group root = file.root();
  try {
    h5::check_format(root, kResultsFormat, kResultsFormatVersion, kResultsFormatVersion);
  } catch (const std::exception& e) {
    throw std::runtime_error(path + ": not a qshape results file (" + e.what() + ")");
  }
  auto cells = cells_of(root);
  TidyResults tables;
  tables.curves.columns = kCurveColumns;
  std::vector<std::map<std::string, std::string>> rows;
  const std::size_t count = root.is_group("runs") ? root.open_group("runs").children().size() : 0;
  if (count > 0) add_cells_from_runs(root.open_group("runs"), count, cells);
  for (std::size_t i = 0; i < count; ++i) {
    const h5::Group g = root.open_group("runs/" + std::to_string(i));
    std::map<std::string, std::string> row;
    for (const std::string& name : g.attr_names()) row[name] = attribute_field(g, name);
    row["run"] = std::to_string(i);
    const auto cell = cells.find(row["cell"]);
    if (cell == cells.end())
      throw std::runtime_error(path + ": run " + std::to_string(i) + " (" + row["run_id"] + ") belongs to cell '" +
                               row["cell"] + "', which neither /summary, the grid nor its runs describe");
    std::tie(row["algo"], row["source_task"], row["target_task"]) = cell->second;
    const auto parts = method_parts(row["method"]);
    row.emplace("base_method", parts[0]);  // target runs carry them; sources and older files do not
    row.emplace("potential", parts[1]);
    row.emplace("terminal_potential", parts[2]);
    row.emplace("direct_optimizer", parts[3]);
    std::vector<double> returns;
    std::vector<std::int64_t> end_steps, lengths;
    if (g.is_group("curves/train")) {
      returns = g.read_1d<double>("curves/train/episode_return");
      end_steps = g.read_1d<std::int64_t>("curves/train/end_step");
      lengths = g.read_1d<std::int64_t>("curves/train/episode_length");
      if (end_steps.size() != returns.size() || lengths.size() != returns.size())
        throw std::runtime_error(g.describe() + ": curves/train datasets differ in length");
    }
    row["episodes"] = std::to_string(returns.size());
    for (std::size_t e = 0; e < returns.size(); ++e) {
      std::vector<std::string> curve;
      for (const char* key : {"run_id", "cell", "algo", "source_task", "target_task", "method", "potential", "seed"})
        curve.push_back(row[key]);
      curve.insert(curve.end(), {std::to_string(e + 1), std::to_string(end_steps[e]), csv::real(returns[e]),
                                 std::to_string(lengths[e])});
      tables.curves.rows.push_back(std::move(curve));
    }
    rows.push_back(std::move(row));
  }
  std::vector<std::string>& columns = tables.runs.columns;
  std::vector<std::string> others;
  for (const auto& row : rows)
    for (const auto& [name, value] : row)
      if (std::find(kRunColumns.begin(), kRunColumns.end(), name) == kRunColumns.end() &&
          std::find(others.begin(), others.end(), name) == others.end())
        others.push_back(name);
  std::sort(others.begin(), others.end());
  for (const std::string& name : kRunColumns)
    if (rows.empty() || std::any_of(rows.begin(), rows.end(), [&](const auto& r) { return r.count(name) > 0; }))
      columns.push_back(name);
  columns.insert(columns.end(), others.begin(), others.end());
  for (const auto& row : rows) {
    std::vector<std::string> fields;
    for (const std::string& name : columns) {
      const auto it = row.find(name);
      fields.push_back(it == row.end() ? "" : it->second);
    }
    tables.runs.rows.push_back(std::move(fields));
  }
  return tables;
}

void write_tidy_csv(const std::filesystem::path& path, const TidyTable& table) {
  csv::File out(path);
  out.row(table.columns);
  for (const auto& row : table.rows) out.row(row);
  out.close();
}

}  // namespace qshape
