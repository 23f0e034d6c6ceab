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

def _write_obj(path, co, comment=None):
    """Writes the template's faces (and UVs) on positions `co` (flat x y z ...), by a temporary name
    renamed into place."""
    nv, nf = len(co) // 3, len(FACES) // 3
    out = ["# %s\n" % comment] if comment else []
    out += ["v %r %r %r\n" % (co[3 * i], co[3 * i + 1], co[3 * i + 2]) for i in range(nv)]
    if UVS is not None:
        out += ["vt %r %r\n" % (UVS[2 * j], UVS[2 * j + 1]) for j in range(3 * nf)]
        out += ["f %d/%d %d/%d %d/%d\n" % (FACES[3 * f] + 1, 3 * f + 1, FACES[3 * f + 1] + 1, 3 * f + 2,
                                           FACES[3 * f + 2] + 1, 3 * f + 3) for f in range(nf)]
    else:
        out += ["f %d %d %d\n" % (FACES[3 * f] + 1, FACES[3 * f + 1] + 1, FACES[3 * f + 2] + 1) for f in range(nf)]
    tmp = path + ".partial"
    with open(tmp, "w") as f:
        f.write("".join(out))
    os.replace(tmp, path)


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
    # The names Maya gave (a clash in the scene makes them unique), so write_rig_folder finds them.
    info = dict(META, mesh=base, blendshape=bs if targets else None)
    net = cmds.createNode("network", name=base + "_info")
    cmds.addAttr(net, longName="superposeRig", dataType="string")
    cmds.setAttr(net + ".superposeRig", json.dumps(info), type="string")
    return base, bs


# The way back from a sculpt (on a target mesh regenerated from the blendShape, or on the target
# itself in the Shape Editor's edit mode: both end up in the blendShape's output): the neutral and every
# muscle action as the deformed mesh shows them, written as a rig folder in the rig's own frame and
# units for `superpose fit SESSION -o RIG --shapes-from FOLDER`, which keeps them and fits the
# correctives again from the scans.
def _rig_info(mesh):
    """The metadata node of the rig on `mesh` (default: the only superpose rig in the scene)."""
    if mesh is not None:
        node = mesh + "_info"
        if not cmds.objExists(node + ".superposeRig"):
            raise RuntimeError("superpose: no rig metadata for mesh %r: looked for the network node %r with the string "
                               "attribute superposeRig (build() creates it)" % (mesh, node))
        return node
    nodes = [n for n in cmds.ls(type="network") if cmds.objExists(n + ".superposeRig")]
    if not nodes:
        raise RuntimeError("superpose: no superpose rig in this scene: looked for a network node with the string "
                           "attribute superposeRig (build() creates <mesh>_info)")
    if len(nodes) > 1:
        raise RuntimeError("superpose: %d superpose rigs in this scene (%s): pass mesh=" % (len(nodes), ", ".join(nodes)))
    return nodes[0]


def _driver(plug):
    src = cmds.listConnections(plug, source=True, destination=False)
    return src[0] if src else None


def write_rig_folder(folder, mesh=None):
    """Writes the neutral (every weight 0) and each muscle action (its weight 1, the others 0) of the
    superpose rig on `mesh` (default: the one in the scene), read from the deformed mesh, into
    `folder`: neutral.obj and shapes/<AU>.obj, in the rig's frame and units. Every weight the user
    had is set back afterwards. Returns how many muscle shapes it wrote."""
    info = json.loads(cmds.getAttr(_rig_info(mesh) + ".superposeRig"))
    if info.get("schema") != "superpose.maya/1":
        raise RuntimeError("superpose: rig metadata of schema %r, this script writes superpose.maya/1" % info.get("schema"))
    mesh, bs = info["mesh"], info["blendshape"]
    shapes, correctives = info["shapes"], info["correctives"]
    # The blendShape's inputs: the unconnected ones (muscle weights, the envelope) are set for each
    # read and set back at the end; the connected ones (the correctives' drivers) are only checked.
    settable, driven = [], []
    envelope = None if bs is None else bs + ".envelope"
    if bs is not None:
        for t in shapes:
            src = _driver(bs + "." + t["maya"])
            if src is not None:
                raise RuntimeError("superpose: the weight %s.%s (%s) is driven by %s: write_rig_folder sets each muscle "
                                   "weight in turn; disconnect it (or delete its keys) and run it again"
                                   % (bs, t["maya"], t["name"], src))
            settable.append(bs + "." + t["maya"])
        for c in correctives:
            plug = bs + "." + c["maya"]
            (driven if _driver(plug) is not None else settable).append(plug)
        (driven if _driver(envelope) is not None else settable).append(envelope)
    names = dict((bs + "." + t["maya"], t["name"]) for t in shapes + correctives) if bs is not None else {}
    kept = [(p, cmds.getAttr(p)) for p in settable]
    unit = cmds.currentUnit(query=True, linear=True)
    cx, cy, cz = info["centre"]

    def read(shape):
        """Object-space points of the deformed mesh, centre added, with `shape` (or none) at 1."""
        on = None if shape is None else bs + "." + shape["maya"]
        for p in settable:
            cmds.setAttr(p, 1.0 if p == on or p == envelope else 0.0)
        for p in driven:
            w, want = cmds.getAttr(p), 1.0 if p == envelope else 0.0
            if abs(w - want) > 1e-9:
                raise RuntimeError("superpose: %s (%s) is %r with %s at 1 and every other muscle at 0, not %r (its "
                                   "driver is not the rig's): the shapes read would not be the rig's"
                                   % (p, names.get(p, "envelope"), w, "no muscle" if shape is None else shape["name"], want))
        co = cmds.xform(mesh + ".vtx[*]", query=True, objectSpace=True, translation=True)
        if len(co) != len(VERTS):
            raise RuntimeError("superpose: %s has %d vertices, this script's rig %d" % (mesh, len(co) // 3, len(VERTS) // 3))
        # Object space leaves out the transform's translate (the centre build() put there): put the
        # rig's centre back, so moving the mesh does not move the rig.
        return array("d", (v + (cx, cy, cz)[i % 3] for i, v in enumerate(co)))

    cmds.currentUnit(linear=info["units"])  # xform answers in the current linear unit
    try:
        neutral = read(None)
        posed = [(t["name"], read(t)) for t in shapes]
    finally:
        for p, w in kept:
            cmds.setAttr(p, w)
        cmds.currentUnit(linear=unit)
    os.makedirs(os.path.join(folder, "shapes"), exist_ok=True)
    note = "superpose rig, units %s, neutral-scan frame; written from Maya by write_rig_folder" % info["units"]
    _write_obj(os.path.join(folder, "neutral.obj"), neutral, note)
    for name, co in posed:
        _write_obj(os.path.join(folder, "shapes", name + ".obj"), co, note)
    return len(posed)


def _built_here():
    """The mesh of this script's rig when the open scene already holds it (None otherwise): a
    metadata node with the same shapes, correctives, rule, units and centre, whatever names Maya
    gave the nodes (another rig of the same mesh name is not this one)."""
    for node in cmds.ls(type="network") or []:
        if not cmds.objExists(node + ".superposeRig"):
            continue
        try:
            info = json.loads(cmds.getAttr(node + ".superposeRig"))
        except ValueError:
            continue
        if all(info.get(k) == META[k] for k in ("schema", "units", "centre", "rule", "shapes", "correctives")):
            return info.get("mesh")
    return None


if __name__ == "__main__":
    here = _built_here()
    if here is not None:
        # Run again in the scene that holds the rig: do not build it twice.
        print("superpose: %s is already in this scene; write_rig_folder(FOLDER) writes its shapes back" % here)
    else:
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
  s += "# Back from a sculpt: write_rig_folder(FOLDER) (defined by running this script; run again where the rig is, it\n";
  s += "# does not build it twice) writes the neutral and the muscle shapes for `superpose fit --shapes-from FOLDER`.\n";
  s += "import json\nimport os\nimport shutil\nimport tempfile\n\nimport maya.cmds as cmds\n";
  detail::py_rig_data(s, rig, meta, centre, order, "on the transform's translate");
  s += kBody;
  return s;
}

void write_maya_script(const std::string& path, const Rig& rig, const MayaExportOptions& options) {
  write_text_atomic(path, maya_script(rig, options));
}

}  // namespace superpose::io
