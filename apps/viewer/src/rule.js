// Corrective activations from the drivers carried in the .glb (mesh.extras.superpose), the
// viewer's port of ActivationPlan::activations (mesh/src/rig.cpp): each corrective, in
// corrective_order, is the product or the minimum of its inputs, an input being a muscle weight or
// the activation of a corrective computed before it.

// superpose: mesh.extras.superpose; weights: {shapeName: weight}. Returns {correctiveName: activation}.
export function correctiveActivations(superpose, weights) {
  const correctives = superpose.correctives || [];
  const byName = new Map(correctives.map((c) => [c.name, c]));
  const order = superpose.corrective_order || correctives.map((_, i) => i);
  const out = {};
  for (const entry of order) {
    const c = typeof entry === 'number' ? correctives[entry] : byName.get(entry);
    if (!c) throw new Error(`superpose extras: corrective_order names an unknown corrective '${entry}'`);
    const d = c.driver;
    if (!d || !Array.isArray(d.inputs) || d.inputs.length === 0)
      throw new Error(`superpose extras: corrective '${c.name}' has no driver inputs`);
    let a = d.kind === 'min' ? Infinity : 1;
    for (const input of d.inputs) {
      let v;
      if (input.shape !== undefined) {
        v = weights[input.shape] ?? 0;
      } else if (input.corrective !== undefined) {
        if (!(input.corrective in out))
          throw new Error(`superpose extras: corrective '${c.name}' reads '${input.corrective}' before it is computed`);
        v = out[input.corrective];
      } else {
        throw new Error(`superpose extras: corrective '${c.name}': driver input without shape or corrective`);
      }
      if (d.kind === 'min') a = Math.min(a, v);
      else if (d.kind === 'product') a *= v;
      else throw new Error(`superpose extras: corrective '${c.name}': driver kind '${d.kind}' (expected product or min)`);
    }
    out[c.name] = a;
  }
  return out;
}
