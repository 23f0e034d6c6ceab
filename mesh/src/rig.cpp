#include "superpose/mesh/rig.hpp"

#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/facs.hpp"

#include <algorithm>
#include <set>

namespace superpose {

std::string to_string(Rule rule) {
  switch (rule) {
    case Rule::product: return "product";
    case Rule::hierarchical: return "hierarchical";
    case Rule::min: return "min";
  }
  return "product";
}

Rule parse_rule(const std::string& text) {
  if (text == "product") return Rule::product;
  if (text == "hierarchical") return Rule::hierarchical;
  if (text == "min") return Rule::min;
  throw InvalidInputError("unknown activation rule '" + text + "' (expected product, hierarchical or min)");
}

Eigen::VectorXd ActivationPlan::activations(const Eigen::VectorXd& w) const {
  Eigen::VectorXd a = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(drivers.size()));
  for (int c : evaluation_order) {
    const Driver& d = drivers[static_cast<size_t>(c)];
    double v = d.kind == Driver::Kind::product ? 1.0 : 1e300;
    for (const DriverInput& in : d.inputs) {
      const double x = in.is_corrective ? a(in.index) : w(in.index);
      v = d.kind == Driver::Kind::product ? v * x : std::min(v, x);
    }
    a(c) = d.inputs.empty() ? 0.0 : v;
  }
  return a;
}

ActivationPlan make_activation_plan(Rule rule, int num_shapes, const std::vector<std::vector<int>>& members) {
  const int nc = static_cast<int>(members.size());
  std::vector<std::set<int>> sets(static_cast<size_t>(nc));
  for (int c = 0; c < nc; ++c) {
    const auto& m = members[static_cast<size_t>(c)];
    if (m.size() < 2) throw InvalidInputError("corrective " + std::to_string(c) + " has fewer than two members");
    for (int i : m)
      if (i < 0 || i >= num_shapes) throw InvalidInputError("corrective " + std::to_string(c) + " names a shape out of range");
    sets[static_cast<size_t>(c)] = std::set<int>(m.begin(), m.end());
    if (sets[static_cast<size_t>(c)].size() != m.size())
      throw InvalidInputError("corrective " + std::to_string(c) + " repeats a member");
    for (int o = 0; o < c; ++o)
      if (sets[static_cast<size_t>(o)] == sets[static_cast<size_t>(c)])
        throw InvalidInputError("correctives " + std::to_string(o) + " and " + std::to_string(c) + " have the same members");
  }
  ActivationPlan plan;
  plan.rule = rule;
  plan.drivers.resize(static_cast<size_t>(nc));
  // Smaller correctives first; ties in declaration order. Every hierarchical input is smaller.
  plan.evaluation_order.resize(static_cast<size_t>(nc));
  for (int c = 0; c < nc; ++c) plan.evaluation_order[static_cast<size_t>(c)] = c;
  std::stable_sort(plan.evaluation_order.begin(), plan.evaluation_order.end(),
                   [&](int a, int b) { return sets[static_cast<size_t>(a)].size() < sets[static_cast<size_t>(b)].size(); });
  for (int c = 0; c < nc; ++c) {
    Driver& d = plan.drivers[static_cast<size_t>(c)];
    const auto& S = sets[static_cast<size_t>(c)];
    auto all_members = [&] {
      for (int i : members[static_cast<size_t>(c)]) d.inputs.push_back({false, i});
    };
    if (rule == Rule::min) {
      d.kind = Driver::Kind::min;
      all_members();
      continue;
    }
    d.kind = Driver::Kind::product;
    if (rule == Rule::product || S.size() == 2) {
      all_members();
      continue;
    }
    // Hierarchical: the two parts that cover S, each a smaller declared corrective or a single
    // member. Prefer the cover whose parts are largest (fewest levels skipped), then the earliest
    // declared; a corrective with no declared sub-corrective at all falls back to its members.
    struct Part {
      bool is_corrective;
      int index;
      std::set<int> set;
    };
    std::vector<Part> parts;
    for (int o = 0; o < nc; ++o) {
      const auto& T = sets[static_cast<size_t>(o)];
      if (T.size() < S.size() && std::includes(S.begin(), S.end(), T.begin(), T.end())) parts.push_back({true, o, T});
    }
    if (parts.empty()) {
      all_members();
      continue;
    }
    for (int i : members[static_cast<size_t>(c)]) parts.push_back({false, i, {i}});
    int best_a = -1, best_b = -1;
    size_t best_score = 0;
    for (size_t a = 0; a < parts.size(); ++a)
      for (size_t b = a + 1; b < parts.size(); ++b) {
        std::set<int> u = parts[a].set;
        u.insert(parts[b].set.begin(), parts[b].set.end());
        if (u != S) continue;
        const size_t score = std::min(parts[a].set.size(), parts[b].set.size()) * 1000 +
                             std::max(parts[a].set.size(), parts[b].set.size());
        if (score > best_score) {
          best_score = score;
          best_a = static_cast<int>(a);
          best_b = static_cast<int>(b);
        }
      }
    if (best_a < 0) {
      all_members();
      continue;
    }
    d.inputs.push_back({parts[static_cast<size_t>(best_a)].is_corrective, parts[static_cast<size_t>(best_a)].index});
    d.inputs.push_back({parts[static_cast<size_t>(best_b)].is_corrective, parts[static_cast<size_t>(best_b)].index});
  }
  return plan;
}

std::string Corrective::name() const { return corrective_name(members); }

int Rig::shape_index(const std::string& name) const {
  for (size_t i = 0; i < shapes.size(); ++i)
    if (shapes[i].name == name) return static_cast<int>(i);
  return -1;
}

int Rig::corrective_index(const std::vector<std::string>& m) const {
  const std::set<std::string> key(m.begin(), m.end());
  for (size_t i = 0; i < correctives.size(); ++i)
    if (std::set<std::string>(correctives[i].members.begin(), correctives[i].members.end()) == key) return static_cast<int>(i);
  return -1;
}

ActivationPlan Rig::plan() const {
  std::vector<std::vector<int>> m;
  m.reserve(correctives.size());
  for (const auto& c : correctives) m.push_back(c.member_indices);
  return make_activation_plan(rule, static_cast<int>(shapes.size()), m);
}

Eigen::VectorXd Rig::weights(const Activations& a) const {
  Eigen::VectorXd w = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(shapes.size()));
  for (const auto& [name, x] : a) {
    const int i = shape_index(name);
    if (i < 0) throw InvalidInputError("activation names unknown shape '" + name + "'");
    w(i) = x;
  }
  return w;
}

std::string single_action(const Activations& activations) {
  std::string one;
  for (const auto& [name, w] : activations) {
    if (!(w > 0)) continue;
    if (!one.empty()) return {};
    one = name;
  }
  return one;
}

RowMatrix3d evaluate(const Rig& rig, const ActivationPlan& plan, const Eigen::VectorXd& w, const EvaluateOptions& options) {
  RowMatrix3d X = rig.neutral.V;
  for (size_t k = 0; k < rig.shapes.size(); ++k) {
    const double wk = w(static_cast<Eigen::Index>(k));
    if (wk != 0.0) X += wk * rig.shapes[k].delta;
  }
  if (options.correctives && !rig.correctives.empty()) {
    const Eigen::VectorXd a = plan.activations(w);
    for (size_t c = 0; c < rig.correctives.size(); ++c) {
      const double ac = a(static_cast<Eigen::Index>(c));
      if (ac != 0.0) X += ac * rig.correctives[c].delta;
    }
  }
  return X;
}

RowMatrix3d evaluate(const Rig& rig, const Activations& activations, const EvaluateOptions& options) {
  return evaluate(rig, rig.plan(), rig.weights(activations), options);
}

}  // namespace superpose
