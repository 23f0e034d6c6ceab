// The superposed blendshape rig, its corrective activation rule, and its one evaluation function.
//
//   x(w) = neutral + sum_k w_k delta_k + sum_c a_c(w) corrective_c
//
// a_c(w) is owned by ActivationPlan below: the solver, the validator, every exporter (which emit
// the plan's drivers in their own language) and the viewer's reference values all come from it.
#pragma once
#include "superpose/mesh/mesh.hpp"

#include <Eigen/Core>
#include <map>
#include <string>
#include <vector>

namespace superpose {

// How a corrective's activation follows from the muscle weights.
enum class Rule {
  product,       // product of the member weights (the default)
  hierarchical,  // the thesis: a pair by the product of its members; a larger corrective by the
                 // product of the activations of two smaller parts that cover it
  min,           // the smallest member weight (Maya's "lowest weighting")
};
std::string to_string(Rule rule);
// Throws InvalidInputError naming the accepted values.
Rule parse_rule(const std::string& text);

// muscle action name -> weight in [0, 1].
using Activations = std::map<std::string, double>;

// One input of a driver: a muscle weight or the activation of another (smaller) corrective.
struct DriverInput {
  bool is_corrective = false;
  int index = 0;  // into shapes or correctives
};

// How one corrective is driven. kind product/min act on `inputs` (all members, or for the
// hierarchical rule two parts whose union is the corrective).
struct Driver {
  enum class Kind { product, min } kind = Kind::product;
  std::vector<DriverInput> inputs;
};

// The drivers of all correctives, in an order where every corrective comes after the correctives
// it reads (evaluation_order).
struct ActivationPlan {
  Rule rule = Rule::product;
  std::vector<Driver> drivers;           // one per corrective, by corrective index
  std::vector<int> evaluation_order;     // corrective indices
  // Activations of every corrective for muscle weights w (#shapes).
  Eigen::VectorXd activations(const Eigen::VectorXd& w) const;
};

// members[c] are indices of the muscle actions of corrective c. Throws InvalidInputError for a
// corrective with fewer than two or repeated members, an index out of range, or two correctives
// with the same member set.
ActivationPlan make_activation_plan(Rule rule, int num_shapes, const std::vector<std::vector<int>>& members);

struct Shape {
  std::string name;   // FACS code, "AU12_L"
  std::string label;  // "Lip Corner Puller Left"
  RowMatrix3d delta;  // #V by 3
};

struct Corrective {
  std::vector<std::string> members;  // session order
  std::vector<int> member_indices;   // into Rig::shapes
  RowMatrix3d delta;                 // #V by 3
  std::string name() const;          // members joined by '+'
};

struct Rig {
  Mesh neutral;  // template topology, in the neutral scan's frame
  std::vector<Shape> shapes;
  std::vector<Corrective> correctives;
  Rule rule = Rule::product;
  std::string units = "mm";

  int shape_index(const std::string& name) const;  // -1 if absent
  int corrective_index(const std::vector<std::string>& members) const;  // by member set; -1 if absent
  ActivationPlan plan() const;  // validated, throws InvalidInputError
  // Muscle weight vector for named activations (unknown names throw InvalidInputError).
  Eigen::VectorXd weights(const Activations& a) const;
};

// The muscle action an activation set holds alone: the name of its one positive weight; empty when
// it has none or several. A capture with one is a single-action capture, as the fit counts one.
std::string single_action(const Activations& activations);

struct EvaluateOptions {
  bool correctives = true;  // false: the pure superposition
};

// The one evaluation of the rig: #V by 3 positions.
RowMatrix3d evaluate(const Rig& rig, const Activations& activations, const EvaluateOptions& options = {});
RowMatrix3d evaluate(const Rig& rig, const ActivationPlan& plan, const Eigen::VectorXd& weights,
                     const EvaluateOptions& options = {});

}  // namespace superpose
