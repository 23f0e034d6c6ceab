// Test helpers of the DCC exports: the ict-demo ground-truth rig, capture cases, small synthetic
// rigs, running tools (node, python3, blender) and reading their float64 outputs.
#pragma once
#include "superpose/mesh/rig.hpp"

#include <string>
#include <vector>

namespace superpose::test {

// The ict-demo ground-truth rig: gt/neutral.obj positions, template.obj faces (and UVs when the
// template has them), gt/shapes/*.obj, gt/correctives/*.obj; names and labels from session.json.
// Built once per process.
const Rig& demo_gt_rig();

// Activations: every capture of the demo session, the same scaled by 0.6, and a few random
// fractional weight sets (fractional weights tell the rules apart).
std::vector<Activations> demo_cases(const Rig& rig, int random_cases = 4);

// A synthetic rig on a grid: `shapes` muscle actions with smooth local bumps (each touches few
// vertices), correctives for the given member lists, optional UVs with a seam (vertices split).
Rig synthetic_rig(const std::vector<std::string>& shape_names, const std::vector<std::vector<std::string>>& correctives,
                  bool uvs, Rule rule = Rule::product, int n = 12);

// Runs a shell command, returns its exit status; its stdout (and stderr if asked) in `output`.
int run_command(const std::string& command, std::string* output = nullptr, bool with_stderr = true);

bool on_path(const std::string& exe);

// Writes cases as a JSON list of {name: weight}.
void write_cases(const std::string& path, const std::vector<Activations>& cases);

// Reads a file of float64 triples into #cases matrices of #rows by 3.
std::vector<RowMatrix3d> read_f64_cases(const std::string& path, size_t cases, Eigen::Index rows);

}  // namespace superpose::test
