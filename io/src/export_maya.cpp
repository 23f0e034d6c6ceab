#include "superpose/io/export_maya.hpp"

#include "script_util.hpp"
#include "superpose/io/atomic_file.hpp"
#include "superpose/io/export_common.hpp"
#include "superpose/mesh/facs.hpp"

#include <cstdio>
#include <set>

using nlohmann::json;

namespace superpose::io {
namespace {

const char* kBody = R"PY(

def _write_obj(path, co):
    nv, nf = len(co) // 3, len(FACES) // 3
    out = ["v %r %r %r\n" % (co[3 * i], co[3 * i + 1], co[3 * i + 2]) for i in range(nv)]
    if UVS is not None:
        out += ["vt %r %r\n" % (UVS[2 * j], UVS[2 * j + 1]) for j in range(3 * nf)]
        out += ["f %d/%d %d/%d %d/%d\n" % (FACES[3 * f] + 1, 3 * f + 1, FACES[3 * f + 1] + 1, 3 * f + 2,
                                           FACES[3 * f + 2] + 1, 3 * f + 3) for f in range(nf)]
    else:
        out += ["f %d %d %d\n" % (FACES[3 * f] + 1, FACES[3 * f + 1] + 1, FACES[3 * f + 2] + 1) for f in range(nf)]
    with open(path, "w") as f:
        f.write("".join(out))


def _import_obj(path, name):
    nodes = cmds.file(path, i=True, type="OBJ", options="mo=0", returnNewNodes=True)
    xf = cmds.ls(nodes, type="transform")[0]
    return cmds.rename(xf, name)


def build():
    """Builds the rig in the open scene; returns (mesh transform, blendShape node)."""
    cmds.currentUnit(linear=META["units"])
    cmds.loadPlugin("objExport", quiet=True)
    tmp = tempfile.mkdtemp(prefix="superpose_")
    try:
        path = os.path.join(tmp, "neutral.obj")
        _write_obj(path, VERTS)
        base = _import_obj(path, META["mesh"])
        targets = []
        for t, tgt in enumerate(META["shapes"] + META["correctives"]):
            idx, d = DELTAS[t]
            co = array("d", VERTS)
            for j, v in enumerate(idx):
                co[3 * v] += d[3 * j]
                co[3 * v + 1] += d[3 * j + 1]
                co[3 * v + 2] += d[3 * j + 2]
            path = os.path.join(tmp, "target%d.obj" % t)
            _write_obj(path, co)
            targets.append(_import_obj(path, tgt["maya"]))
            os.remove(path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    bs = base
    if targets:
        bs = cmds.blendShape(*(targets + [base]), name=META["blendshape"])[0]
        cmds.delete(targets)
    for c in META["correctives"]:
        d = c["driver"]
        ins = [bs + "." + src["maya"] for src in d["inputs"]]
        out = bs + "." + c["maya"]
        if META["rule"] == "hierarchical" and len(ins) == 2:
            md = cmds.createNode("multiplyDivide", name=c["maya"] + "_mult")
            cmds.setAttr(md + ".operation", 1)
            cmds.connectAttr(ins[0], md + ".input1X")
            cmds.connectAttr(ins[1], md + ".input2X")
            cmds.connectAttr(md + ".outputX", out)
        else:
            cs = cmds.createNode("combinationShape", name=c["maya"] + "_comb")
            cmds.setAttr(cs + ".combinationMethod", 1 if d["kind"] == "min" else 0)
            for j, src in enumerate(ins):
                cmds.connectAttr(src, cs + ".inputWeight[%d]" % j)
            cmds.connectAttr(cs + ".outputWeight", out)
    cx, cy, cz = META["centre"]
    cmds.setAttr(base + ".translate", cx, cy, cz, type="double3")
    net = cmds.createNode("network", name=META["mesh"] + "_info")
    cmds.addAttr(net, longName="superposeRig", dataType="string")
    cmds.setAttr(net + ".superposeRig", json.dumps(META), type="string")
    return base, bs


if __name__ == "__main__":
    build()
)PY";

const std::set<std::string>& reserved() {
  static const std::set<std::string> r{"weight", "envelope", "input", "output", "message", "caching", "nodeState",
                                       "frozen", "origin", "icon", "target", "w", "en", "ip", "og", "msg"};
  return r;
}

}  // namespace

std::string maya_name(const std::string& name) {
  std::string o;
  for (unsigned char c : name) {
    if ((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_') o += static_cast<char>(c);
    else if (c == '+') o += "__";
    else {
      char b[8];
      std::snprintf(b, sizeof b, "_x%02X_", c);
      o += b;
    }
  }
  if (o.empty() || (o[0] >= '0' && o[0] <= '9')) o = "n" + o;
  if (reserved().count(o)) o = "t_" + o;
  return o;
}

std::vector<std::string> maya_names(const std::vector<std::string>& names) {
  std::vector<std::string> out;
  std::set<std::string> used;
  for (const auto& n : names) {
    const std::string base = maya_name(n);
    std::string m = base;
    for (int k = 2; used.count(m); ++k) m = base + "_" + std::to_string(k);
    used.insert(m);
    out.push_back(m);
  }
  return out;
}

std::string maya_script(const Rig& rig, const MayaExportOptions& opt) {
  check_exportable(rig);
  metres_per_unit(rig.units);
  const ActivationPlan plan = rig.plan();
  const Eigen::Vector3d centre = export_centre(rig);
  std::vector<std::string> names;
  for (const auto& s : rig.shapes) names.push_back(s.name);
  for (const auto& c : rig.correctives) names.push_back(c.name());
  const std::vector<std::string> mn = maya_names(names);
  json shapes = json::array(), correctives = json::array();
  for (size_t k = 0; k < rig.shapes.size(); ++k) {
    const auto region = facs_region(rig.shapes[k].name);
    shapes.push_back({{"name", rig.shapes[k].name}, {"maya", mn[k]}, {"label", rig.shapes[k].label},
                      {"region", region ? to_string(*region) : "other"}});
  }
  for (size_t c = 0; c < rig.correctives.size(); ++c) {
    json d = driver_json(rig, plan, static_cast<int>(c));
    const Driver& dr = plan.drivers[c];
    for (size_t j = 0; j < dr.inputs.size(); ++j)
      d["inputs"][j]["maya"] = mn[dr.inputs[j].is_corrective ? rig.shapes.size() + static_cast<size_t>(dr.inputs[j].index)
                                                             : static_cast<size_t>(dr.inputs[j].index)];
    correctives.push_back({{"name", rig.correctives[c].name()}, {"maya", mn[rig.shapes.size() + c]},
                           {"members", rig.correctives[c].members}, {"driver", d}});
  }
  // Correctives in evaluation order so that every driver's inputs exist before it is wired.
  json ordered = json::array();
  std::vector<int> order = plan.evaluation_order;
  for (int c : order) ordered.push_back(correctives[static_cast<size_t>(c)]);
  // DELTAS must follow the same order as META["shapes"] + META["correctives"].
  const json meta{{"schema", "superpose.maya/1"}, {"mesh", maya_name(opt.mesh_name)},
                  {"blendshape", maya_name(opt.blendshape_name)}, {"units", rig.units},
                  {"centre", {centre.x(), centre.y(), centre.z()}}, {"rule", to_string(rig.rule)},
                  {"shapes", shapes}, {"correctives", ordered}};
  std::string s;
  s += "# superpose rig for Maya (maya.cmds), generated by superpose: run it in the Script Editor (Python) or in\n";
  s += "# mayapy after maya.standalone.initialize(). " + std::to_string(rig.shapes.size()) + " muscle actions, " +
       std::to_string(rig.correctives.size()) + " correctives, rule " + to_string(rig.rule) + ", units " + rig.units + ".\n";
  s += "import json\nimport os\nimport shutil\nimport tempfile\n\nimport maya.cmds as cmds\n";
  detail::py_rig_data(s, rig, meta, centre, order, "on the transform's translate");
  s += kBody;
  return s;
}

void write_maya_script(const std::string& path, const Rig& rig, const MayaExportOptions& options) {
  write_text_atomic(path, maya_script(rig, options));
}

}  // namespace superpose::io
