"""A recording stand-in for maya.cmds, for testing superpose's Maya export without Maya.

It implements only the commands and flags the exported script uses, with the signatures of the
Maya command reference (an unknown flag is a TypeError, as Maya rejects it), builds the node graph
in memory (nodes, attributes, connections), and can evaluate it: a blendShape's weights follow
their connections through combinationShape (combinationMethod 0 multiply, 1 lowest weighting) and
multiplyDivide (operation 1 multiply) nodes, and the deformed mesh is base + envelope * sum w_i
(target_i - base) in object space, plus the transform's translate in world space. Points are held
in the linear unit that was current when the mesh was imported; xform answers in the current one
(as Maya returns linear values in the UI unit; other attributes are not converted). Names are
checked against Maya's node/attribute name rules.

Beyond maya.cmds, for the tests only: deformed_points (world positions) and sculpt_target (edits a
blendShape target's stored deltas, as sculpting the target in Maya's Shape Editor does).
"""
import re

import numpy as np

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# Linear units and their length in centimetres (Maya's internal unit).
_LINEAR_UNITS = {"mm": 0.1, "millimeter": 0.1, "cm": 1.0, "centimeter": 1.0, "m": 100.0, "meter": 100.0, "km": 1e5,
                 "kilometer": 1e5, "in": 2.54, "inch": 2.54, "ft": 30.48, "foot": 30.48, "yd": 91.44, "yard": 91.44,
                 "mi": 160934.4, "mile": 160934.4}
_PLUGINS = ("objExport",)


class Node(object):
    def __init__(self, name, type_):
        self.name, self.type, self.attrs = name, type_, {}
        self.points = None      # mesh transforms: the shape's points (object space)
        self.unit = None        # mesh transforms: the linear unit of `points`
        self.targets = []       # blendShape: (alias, points)
        self.base = None        # blendShape: base transform name


class Scene(object):
    def __init__(self):
        self.nodes = {}
        self.connections = {}   # destination plug -> source plug
        self.unit = "cm"
        self.plugins = set()
        self.log = []           # (command, args, kwargs)

    def unique(self, name):
        if name not in self.nodes:
            return name
        base = name.rstrip("0123456789")
        k = 1
        while "%s%d" % (base, k) in self.nodes:
            k += 1
        return "%s%d" % (base, k)


scene = Scene()


def _check_name(name, what):
    if not _NAME.match(name):
        raise RuntimeError("Maya would reject %s name %r" % (what, name))


def _rec(cmd, args, kwargs):
    scene.log.append((cmd, args, kwargs))


def reset():
    global scene
    scene = Scene()


def currentUnit(linear=None, query=False):
    _rec("currentUnit", (), {"linear": linear, "query": query})
    if query:
        if linear is not True:
            raise RuntimeError("currentUnit: query needs the flag to query (linear=True)")
        return scene.unit
    if linear not in _LINEAR_UNITS:
        raise RuntimeError("currentUnit: invalid linear unit %r" % (linear,))
    scene.unit = linear


def loadPlugin(name, quiet=False):
    _rec("loadPlugin", (name,), {"quiet": quiet})
    if name not in _PLUGINS:
        raise RuntimeError("loadPlugin: no plug-in %r" % name)
    scene.plugins.add(name)
    return [name]


def _parse_obj(path):
    pts = []
    with open(path) as f:
        for line in f:
            if line.startswith("v "):
                x, y, z = line.split()[1:4]
                pts.append((float(x), float(y), float(z)))
    return pts


def file(path, i=False, type=None, options=None, returnNewNodes=False):
    _rec("file", (path,), {"i": i, "type": type, "options": options, "returnNewNodes": returnNewNodes})
    if not i:
        raise RuntimeError("file: the stand-in supports import (i=True) only")
    if type != "OBJ" or "objExport" not in scene.plugins:
        raise RuntimeError("file: type OBJ needs the objExport plug-in loaded")
    xf = Node(scene.unique("polySurface1"), "transform")
    xf.points = _parse_obj(path)
    xf.unit = scene.unit
    xf.attrs["translate"] = (0.0, 0.0, 0.0)
    shape = Node(scene.unique(xf.name + "Shape"), "mesh")
    scene.nodes[xf.name] = xf
    scene.nodes[shape.name] = shape
    xf.shape = shape.name
    return [xf.name, shape.name] if returnNewNodes else path


def ls(nodes=None, type=None):
    _rec("ls", (nodes,), {"type": type})
    names = list(scene.nodes) if nodes is None else list(nodes)
    return [n for n in names if n in scene.nodes and (type is None or scene.nodes[n].type == type)]


def rename(old, new):
    _rec("rename", (old, new), {})
    _check_name(new, "node")
    node = scene.nodes.pop(old)
    node.name = scene.unique(new)
    scene.nodes[node.name] = node
    return node.name


def blendShape(*objects, **kwargs):
    _rec("blendShape", objects, kwargs)
    allowed = {"name", "origin", "frontOfChain"}
    bad = set(kwargs) - allowed
    if bad:
        raise TypeError("blendShape: unsupported flags %s" % sorted(bad))
    *targets, base = objects
    b = scene.nodes[base]
    name = scene.unique(kwargs.get("name", "blendShape1"))
    _check_name(name, "node")
    bs = Node(name, "blendShape")
    bs.base = base
    for t in targets:
        tn = scene.nodes[t]
        if len(tn.points) != len(b.points):
            raise RuntimeError("blendShape: target %s has %d points, base %d" % (t, len(tn.points), len(b.points)))
        _check_name(t, "attribute")
        if any(a == t for a, _ in bs.targets):
            raise RuntimeError("blendShape: two targets named %s" % t)
        bs.targets.append((t, np.asarray(tn.points, dtype=float) - np.asarray(b.points, dtype=float)))
        bs.attrs[t] = 0.0
    bs.attrs["envelope"] = 1.0
    scene.nodes[name] = bs
    return [name]


def delete(objects):
    _rec("delete", (objects,), {})
    for o in ([objects] if isinstance(objects, str) else objects):
        node = scene.nodes.pop(o)
        if getattr(node, "shape", None):
            scene.nodes.pop(node.shape, None)


_DEFAULTS = {
    "combinationShape": {"combinationMethod": 0, "outputWeight": 0.0},
    "multiplyDivide": {"operation": 1, "input1X": 0.0, "input2X": 1.0, "outputX": 0.0},
    "network": {},
}


def createNode(type_, name=None):
    _rec("createNode", (type_,), {"name": name})
    if type_ not in _DEFAULTS:
        raise RuntimeError("createNode: the stand-in does not know node type %r" % type_)
    name = scene.unique(name or type_ + "1")
    _check_name(name, "node")
    n = Node(name, type_)
    n.attrs.update(_DEFAULTS[type_])
    scene.nodes[name] = n
    return name


def _split(plug):
    node, attr = plug.split(".", 1)
    if node not in scene.nodes:
        raise RuntimeError("no node %r (plug %r)" % (node, plug))
    return scene.nodes[node], attr


def _known_attr(n, attr):
    if n.type == "combinationShape" and re.match(r"^inputWeight\[\d+\]$", attr):
        return True
    return attr in n.attrs


def addAttr(node, longName=None, dataType=None, attributeType=None):
    _rec("addAttr", (node,), {"longName": longName, "dataType": dataType, "attributeType": attributeType})
    _check_name(longName, "attribute")
    n = scene.nodes[node]
    if longName in n.attrs:
        raise RuntimeError("addAttr: %s already has %s" % (node, longName))
    n.attrs[longName] = "" if dataType == "string" else 0.0


def setAttr(plug, *values, **kwargs):
    _rec("setAttr", (plug,) + values, kwargs)
    bad = set(kwargs) - {"type"}
    if bad:
        raise TypeError("setAttr: unsupported flags %s" % sorted(bad))
    n, attr = _split(plug)
    if not _known_attr(n, attr):
        raise RuntimeError("setAttr: no attribute %s" % plug)
    if plug in scene.connections:
        raise RuntimeError("setAttr: %s is connected and cannot be set" % plug)
    t = kwargs.get("type")
    if t == "string":
        n.attrs[attr] = values[0]
    elif t == "double3" or len(values) > 1:
        n.attrs[attr] = tuple(float(v) for v in values)
    else:
        n.attrs[attr] = values[0]


def objExists(name):
    """True for an existing node, or an existing attribute of one ("node.attr")."""
    _rec("objExists", (name,), {})
    node, _, attr = name.partition(".")
    if node not in scene.nodes:
        return False
    return not attr or _known_attr(scene.nodes[node], attr)


def listConnections(plug, source=True, destination=True):
    """The nodes connected to a plug (as sources and/or destinations); None when there are none, as in Maya."""
    _rec("listConnections", (plug,), {"source": source, "destination": destination})
    n, attr = _split(plug)
    if not _known_attr(n, attr):
        raise RuntimeError("listConnections: no attribute %s" % plug)
    found = []
    if source and plug in scene.connections:
        found.append(scene.connections[plug].split(".", 1)[0])
    if destination:
        found += [dst.split(".", 1)[0] for dst, src in scene.connections.items() if src == plug]
    return found or None


_ALL_VERTICES = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)\.vtx\[\*\]$")


def xform(*objects, query=False, objectSpace=False, translation=False):
    """Query mode only: the object-space positions of every vertex of a mesh ("mesh.vtx[*]"), after its
    deformers, as a flat list x0 y0 z0 x1 ... in the current linear unit."""
    _rec("xform", objects, {"query": query, "objectSpace": objectSpace, "translation": translation})
    if not (query and objectSpace and translation) or len(objects) != 1:
        raise RuntimeError("xform: the stand-in models query=True, objectSpace=True, translation=True on one object")
    m = _ALL_VERTICES.match(objects[0])
    if not m or m.group(1) not in scene.nodes or scene.nodes[m.group(1)].points is None:
        raise RuntimeError("xform: %r is not every vertex of a mesh (MESH.vtx[*])" % objects[0])
    pts = _object_points(m.group(1)) * (_LINEAR_UNITS[scene.nodes[m.group(1)].unit] / _LINEAR_UNITS[scene.unit])
    return [float(v) for v in pts.ravel()]


def connectAttr(src, dst, force=False):
    _rec("connectAttr", (src, dst), {"force": force})
    for p in (src, dst):
        n, attr = _split(p)
        if not _known_attr(n, attr):
            raise RuntimeError("connectAttr: no attribute %s" % p)
    if dst in scene.connections and not force:
        raise RuntimeError("connectAttr: %s is already connected" % dst)
    scene.connections[dst] = src


def getAttr(plug):
    _rec("getAttr", (plug,), {})
    return value(plug)


# ------------------------------------------------------------------------- evaluation (stand-in only)
def value(plug):
    if plug in scene.connections:
        return value(scene.connections[plug])
    n, attr = _split(plug)
    if n.type == "combinationShape" and attr == "outputWeight":
        ins = sorted((int(p[len(n.name) + len(".inputWeight["):-1]), p) for p in scene.connections
                     if p.startswith(n.name + ".inputWeight["))
        vals = [value(p) for _, p in ins]
        if not vals:
            return 0.0
        if n.attrs["combinationMethod"] == 0:
            r = 1.0
            for v in vals:
                r *= v
            return r
        if n.attrs["combinationMethod"] == 1:
            return min(vals)
        raise RuntimeError("combinationShape: method %r not modelled" % n.attrs["combinationMethod"])
    if n.type == "multiplyDivide" and attr == "outputX":
        if n.attrs["operation"] != 1:
            raise RuntimeError("multiplyDivide: operation %r not modelled" % n.attrs["operation"])
        return value(n.name + ".input1X") * value(n.name + ".input2X")
    if n.type == "combinationShape" and attr.startswith("inputWeight["):
        return 0.0
    return n.attrs[attr]


def _object_points(mesh):
    """Object-space points (#points by 3 array) of a mesh transform after its blendShape, if any."""
    node = scene.nodes[mesh]
    pts = np.asarray(node.points, dtype=float).copy()
    for bs in scene.nodes.values():
        if bs.type != "blendShape" or bs.base != mesh:
            continue
        env = value(bs.name + ".envelope")
        for alias, delta in bs.targets:
            w = env * value(bs.name + "." + alias)
            if w != 0.0:
                pts += w * delta
    return pts


def deformed_points(blendshape):
    """World positions (#points by 3 array) of the blendShape's base mesh at the current weights."""
    base = scene.nodes[blendshape].base
    return _object_points(base) + np.asarray(scene.nodes[base].attrs["translate"], dtype=float)


def sculpt_target(blendshape, alias, edit):
    """Sculpts a target as Maya's Shape Editor does in its edit mode, by changing the deltas the
    blendShape stores for it: `edit` maps the #points by 3 array of deltas to the new one."""
    bs = scene.nodes[blendshape]
    for k, (a, delta) in enumerate(bs.targets):
        if a == alias:
            new = np.asarray(edit(delta.copy()), dtype=float)
            if new.shape != delta.shape:
                raise RuntimeError("sculpt_target: %s has %d points" % (alias, len(delta)))
            bs.targets[k] = (a, new)
            return
    raise RuntimeError("sculpt_target: %s has no target %s" % (blendshape, alias))
