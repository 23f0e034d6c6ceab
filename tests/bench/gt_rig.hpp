// The ground-truth rig of a dataset (gt/neutral.obj, gt/shapes/, gt/correctives/ with template.obj's
// faces), for tests and benchmarks only: the product never reads gt/.
#pragma once
#include "superpose/io/mesh_io.hpp"
#include "superpose/mesh/facs.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/rig.hpp"
#include "superpose/mesh/session.hpp"

#include <string>

namespace superpose::bench {

inline Rig read_gt_rig(const std::string& dataset, const Session& session) {
  io::ReadMeshOptions ro;
  ro.allow_empty = true;  // gt meshes are vertex lists
  ro.compute_normals = false;
  const Mesh tmpl = io::read_obj(dataset + "/template.obj");
  Rig rig;
  rig.neutral = io::read_obj(dataset + "/gt/neutral.obj", ro);
  rig.neutral.F = tmpl.F;
  rig.neutral.UV = tmpl.UV;
  rig.neutral.FUV = tmpl.FUV;
  compute_normals(rig.neutral);
  rig.rule = session.rule;
  for (const auto& s : session.shapes) {
    const Mesh m = io::read_obj(dataset + "/gt/shapes/" + s.name + ".obj", ro);
    rig.shapes.push_back({s.name, s.label, m.V - rig.neutral.V});
  }
  for (const auto& members : session.correctives) {
    const Mesh m = io::read_obj(dataset + "/gt/correctives/" + corrective_name(members) + ".obj", ro);
    Corrective c;
    c.members = members;
    for (const auto& name : members) c.member_indices.push_back(rig.shape_index(name));
    c.delta = m.V - rig.neutral.V;
    rig.correctives.push_back(c);
  }
  return rig;
}

}  // namespace superpose::bench
