// The shared machinery of the non-rigid fits: correspondences from a template-topology model to
// an aligned scan surface, and the regularised linear solve for one displacement field.
//
// Every stage (neutral, muscles, correctives) fits fields D (#V by 3) so that for each capture c
//   x_c = B_c + a_c D            (B_c: the part of the model already known, a_c: D's coefficient)
// lies on the capture's scan. For fixed correspondences the energy is
//   sum_c sum_i m_i w_ci |x_ci - t_ci|^2 + lambda D^T (L^T M^-1 L) D + sum_i mu_i m_i |D_i|^2
//   + landmark terms,
// with m_i the vertex areas (so weights are per unit area, independent of the mesh density),
// t_ci the projection of x_ci onto the scan's tangent plane at its closest point blended with the
// closest point itself (point-to-plane with a little point-to-point), and w_ci robust weights.
// This is a #V by #V sparse SPD system, the same matrix for x, y and z; its pattern never changes,
// so it is assembled into a fixed sparsity pattern and factorised by sparse Cholesky.
#pragma once
#include "superpose/mesh/closest_point.hpp"
#include "superpose/mesh/laplacian.hpp"
#include "superpose/mesh/mesh.hpp"

#include <array>
#include <functional>
#include <memory>
#include <vector>

namespace superpose::solver {

struct CorrespondenceOptions {
  double max_distance_mm = 4.0;        // pairs farther apart are rejected
  double max_normal_angle_deg = 60.0;  // between the model normal and the scan normal
  bool reject_border = true;           // reject pairs whose closest point is on a scan border/hole rim
  double robust_scale_factor = 2.5;    // Cauchy weight scale in robust sigmas of the residual
  double min_robust_scale_mm = 0.05;
  double point_to_point = 0.1;         // blend towards the closest point (0 = pure point-to-plane)
  // Reciprocity (model -> scan pairs, when find_correspondences is given the model's surface): a
  // pair whose scan point lies closer than `reciprocal_ratio` times the pair's length to a part of
  // the model more than `reciprocal_gap_mm` away from the vertex is rejected: the scan point is
  // another sheet's (the outer lip seen from the inner lip, the nose from under it). 0: off.
  double reciprocal_ratio = 0.0;
  double reciprocal_gap_mm = 1.0;
  // The scan's border (check_scan_border): scanners differ there. Some borders are as clean as the
  // inside (ict-dev's: the border ring's and the next ring's median roughness are 1.14-1.22 times
  // the inside's), others ragged at grazing silhouettes and trims (1 mm of extra noise on the border
  // ring, 0.5 on the next: 3.2-3.5 and 2.0-2.1). Each ring from the border (up to border_max_rings) whose roughness is
  // more than border_roughness_ratio times the inside's, counted from the border while they are,
  // weighs 1 / ratio^2 in both directions (the inverse of its noise variance against the
  // inside's): its data still place the rim, but its noise does not. 0: every such ring weighs 1.
  double border_roughness_ratio = 1.5;
  int border_max_rings = 3;
  // Scan -> model pairs: a scan point whose closest model point faces away from it (beyond the
  // normal angle) or lies on the model's border is paired instead with the closest model skin that
  // faces its way (MeshSurface::closest_facing), within the same distance; until then such a point
  // pulled nothing. The template's lids and lips curl inward at the eye and mouth openings, so the
  // scan of a lid closing over the eye found the curl's underside first (ict-dev AU43_L: the
  // closest model point of the scan points over the neutral's eye opening 1.3 mm away, normals 53
  // degrees apart at the median, none on the border) and the lid moved half as far as the truth's.
  // Only where the closest model face has a vertex within facing_reach_mm of an opening (the
  // template's border loops but the longest; near_openings): everywhere, the folds of the ears
  // paired ict-demo's AU15_L with the wrong fold (a patch by the ear moved 2.1 mm instead of 0.9).
  // On for the fields (field_correspondence_defaults), off for the neutral fit (measured worse
  // there: refined neutral 0.167 -> 0.172 mm). The other direction (a model vertex whose closest
  // scan point faces away searched again on the scan) measured no better and is not offered.
  bool facing_search = false;
  double facing_reach_mm = 10.0;
  // A scan's flat triangles are chords of the skin: at barycentric b in a triangle (p_0, p_1, p_2)
  // the skin of mean curvature k lies (k/2) sum_j b_j |p_j - q|^2 off the chord (outside where it
  // curves away from its normal). The model-to-scan closest point is lifted by this share of that,
  // along the model's normal, with k the model's curvature at the vertex (find_correspondences'
  // `curvature`, mean_curvature; none given or empty: no lift; any other size than the
  // model's vertices is a SolverError): the template's as it stands in the neutral
  // fit and the neutral's refinement, the refined neutral's in the fields (a field's own
  // curvature could feed its lift; measured the same on ict-dev). The model's own flat triangles
  // err the other way against the scan points; until session 38 half the lift balanced the two
  // (fitting.md section 2: refined neutral on ict-dev 0.167 -> 0.159 mm; the whole lift 0.171),
  // and since then model_chord_lift corrects that direction and the fits take the whole lift
  // (field_correspondence_defaults, neutral_correspondence_defaults; this default of 0.5 is for
  // callers that do not). The scan's normals are not used: they carry its noise (session 17's
  // blend of the scan's tangent planes: 0.160 on ict-dev, but the noise copies' neutrals got worse).
  double chord_lift = 0.5;
  // No lift where the scan triangle's longest edge spans more than this angle (radians) of the
  // model's curvature: there the chord no longer samples the skin finely enough for its sagitta
  // to describe it (the pole of a coarse scan, a sharp lip or eyelid rim).
  double chord_lift_max_bend = 0.5;
  // The other direction's chords: a scan point pairs with the model's flat triangle at barycentric
  // b, and the model's skin lies (k/2) sum_j b_j |x_j - q|^2 off that triangle (k the model's
  // curvature at its corners, blended by b; find_scan_to_model's `curvature`, which the fits give
  // as curvature_into_border's). The pair's residual is taken to that skin, times this share, so
  // that a convex patch's flat triangles are not pushed out onto the scan's points (which lie on
  // the skin, not on its chords). The same chord_lift_max_bend bound. 0 here (off); the fits take
  // 1 with chord_lift 1 (session 38, results version 2026-12-25.3; docs/benchmarks.md, Fit):
  // every copy of ict-dev's scans gets a better neutral by 0.001-0.005 mm, the held-out-like copy
  // captures mean 0.340 -> 0.332, worst 0.719 -> 0.673, novel 0.304 -> 0.292, while ict-dev's
  // own singles median goes 0.217 -> 0.225 (its captures move within rounding's reach).
  double model_chord_lift = 0.0;
};

// How far to trust each scan vertex (CorrespondenceOptions::border_roughness_ratio). Roughness is
// neighbour_plane_height; the inside is every vertex farther than
// border_max_rings rings from the border (all of them when that leaves fewer than a hundred).
// The check depends on the scan alone, not on its pose (about 35 ms for a 40k-vertex scan).
struct ScanBorder {
  Eigen::VectorXd weight;               // per scan vertex, in (0, 1]
  int rough_rings = 0;                  // rings from the border weighed down
  std::vector<double> roughness_ratio;  // per ring from the border: its median roughness over the inside's
  // Sets the weights on a surface of the scan (any pose) when some ring is weighed down:
  // find_correspondences multiplies each pair's weight by the surface's weight at its closest point.
  void mark(MeshSurface& surface) const;
};
ScanBorder check_scan_border(const Mesh& scan, const CorrespondenceOptions& options);

// Margins of the ICP loops' closest-point caches (ClosestPointCache): they change the time only,
// never an answer. Measured on ict-dev, muscle stage, thread-seconds of the searches (model ->
// scan / scan -> model): without caches 13.0 / 13.0; margins 0.1 / 0.1 mm: 3.9 / 9.5; 0.25 / 0.25:
// 4.4 / 8.4; 0.5 / 0.5: 5.0 / 6.4; 0.15 / 0.5: 3.7 / 6.5; 0.15 / 0.7: 4.2 / 6.7. The scan side
// only sees the model vertex move; the model side also pays for the model's own motion.
constexpr double kScanSearchSlackMm = 0.15;
constexpr double kModelSearchSlackMm = 0.5;

// Per model vertex: where it should go and how much it is trusted.
struct Correspondences {
  RowMatrix3d target;        // #V by 3 targets t_i
  Eigen::VectorXd weight;    // #V robust weights in [0, 1] (0: rejected)
  Eigen::VectorXd residual;  // #V signed point-to-plane residuals (mm), 0 where rejected
  double robust_sigma = 0.0; // robust scale of the residuals (mm)
  int num_valid = 0;
  double weighted_rms = 0.0; // sqrt(sum m w r^2 / sum m w)
};

// Closest points on `scan` for the model positions X (with vertex normals NX); only vertices with
// active[i] are considered (empty: all). Parallel over vertices, deterministic.
// `cache` (optional, in/out, one entry per vertex): what each vertex's search found last time (an
// ICP loop moves the model a little per iteration), so most searches need no tree descent
// (ClosestPointCache). The result does not depend on it, only the time does.
Correspondences find_correspondences(const RowMatrix3d& X, const RowMatrix3d& NX, const MeshSurface& scan,
                                     const std::vector<bool>& active, const CorrespondenceOptions& options, int threads = 0,
                                     ClosestPointCache* cache = nullptr, const MeshSurface* model = nullptr,
                                     const Eigen::VectorXd* curvature = nullptr);
// Per vertex, the mean curvature of (X, F) in 1/mm, positive where the surface curves away from
// its vertex normals N (vertex_normals), clamped to +-1 / mm: each edge's normal curvature from its end normals,
// (n_i - n_j).(x_i - x_j) / |x_i - x_j|^2 (1/R on a sphere, any edge), averaged over a vertex's
// edges. No cotangents: they blow up on the thin, high-valence fans of poles and seams (a jittered
// latitude-longitude sphere: 13 / R off at worst, this 1.2 / R, where short edges' vertex normals
// lean; weighting the edges by their squared length there gave 0.4 / R but measured worse on the
// scans, fitting.md section 2). 0 on the `border` vertices and their neighbours (a border vertex's
// normal sees one side only).
Eigen::VectorXd mean_curvature(const RowMatrix3d& X, const RowMatrix3d& N, const RowMatrix3i& F, const std::vector<bool>& border);
// mean_curvature's k with its border vertices and their neighbours (where it reads 0) given the
// mean of their known neighbours, ring by ring inwards from the skin (up to `rings` rings): for
// model_chord_lift, whose zero at the template's border would leave the border's triangles
// unlifted against lifted ones next to them, and push that border out of the skin wherever a scan
// reaches it (the synthetic head's clean rim: 0.097 mm without the lift, 0.148 with it and the
// zeros, 0.053 with this).
Eigen::VectorXd curvature_into_border(const Eigen::VectorXd& k, const RowMatrix3i& F, const std::vector<bool>& border, int rings = 4);
// The same fill planned once for a topology (which vertices take their known neighbours' mean,
// ring by ring), for fits that refill every iteration on the same mesh; apply() gives exactly
// curvature_into_border's values.
class BorderCurvatureFill {
 public:
  BorderCurvatureFill(const RowMatrix3i& F, const std::vector<bool>& border, int num_vertices, int rings = 4);
  Eigen::VectorXd apply(const Eigen::VectorXd& k) const;

 private:
  int num_vertices_ = 0;
  std::vector<int> filled_;   // vertices in fill order (ring by ring)
  std::vector<int> offsets_;  // filled_[i] takes the mean of sources_[offsets_[i] .. offsets_[i + 1])
  std::vector<int> sources_;
};

// The other direction: every usable scan point pulls the model surface at its closest point
// (barycentric combination of a model triangle's vertices) along the model's normal. Where the scan
// has a hole nothing pulls, so the regulariser fills it instead of the hole's rim.
struct BaryConstraint {
  int v[3] = {0, 0, 0};
  double b[3] = {0, 0, 0};
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
  double weight = 0.0;  // robust weight times the scan point's area
  // The model face the coordinates are on (v are its corners in its order), so that the solve adds
  // the pair's couplings at slots found once per face; -1: not known (then each is looked up).
  int face = -1;
};
struct ScanToModel {
  std::vector<BaryConstraint> constraints;
  double weighted_rms = 0.0;
  int num_valid = 0;
  double robust_sigma = 0.0;  // robust scale of the point-to-plane residuals (mm): the scan's noise
                              // where the model fits, whatever the template's density
};
// `scan_points` are scan vertices in the model's frame with their normals and areas; `usable`
// marks those not on or next to the scan's border (empty: all).
ScanToModel find_scan_to_model(const RowMatrix3d& X, const RowMatrix3i& F, const RowMatrix3d& scan_points,
                               const RowMatrix3d& scan_normals, const Eigen::VectorXd& scan_areas,
                               const std::vector<bool>& usable, const CorrespondenceOptions& options, int threads = 0);
// The same against a prepared model surface (positions already updated to the model's), with
// an optional per-scan-point cache as in find_correspondences (the model moves between calls;
// the surface's motion bound keeps the cached answers exact).
// `facing_vertices` (optional, #V flags of the model): the facing search (options.facing_search)
// only for scan points whose closest model face has a flagged vertex (nullptr or empty: everywhere).
// `curvature` (#V, optional; the fits pass curvature_into_border's) feeds options.model_chord_lift
// (empty: no lift; another size: SolverError).
ScanToModel find_scan_to_model(const MeshSurface& model, const RowMatrix3d& scan_points, const RowMatrix3d& scan_normals,
                               const Eigen::VectorXd& scan_areas, const std::vector<bool>& usable,
                               const CorrespondenceOptions& options, int threads = 0, ClosestPointCache* cache = nullptr,
                               const std::vector<bool>* facing_vertices = nullptr, const Eigen::VectorXd* curvature = nullptr);

// #V flags: the vertices within `reach_mm` of one of the mesh's openings, its border loops other
// than the longest (a face's eyes and mouth; the longest is its outer border). All false when it
// has none or reach_mm <= 0.
std::vector<bool> near_openings(const RowMatrix3d& V, const RowMatrix3i& F, double reach_mm);
// Per vertex, the distance to the nearest vertex of the mesh's openings (as above) for which
// `rim(v)` holds (empty function: all of them). Empty when there is no such vertex.
std::vector<double> distance_to_openings(const RowMatrix3d& V, const RowMatrix3i& F, const std::function<bool(int)>& rim = {});

// A soft point constraint on one vertex (landmarks): weight * |x_v - position|^2.
struct PointConstraint {
  int vertex = 0;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  double weight = 0.0;
};

// The data of one capture in a field solve: x = base + coefficient * D.
struct FieldData {
  double coefficient = 1.0;
  const RowMatrix3d* base = nullptr;
  const Correspondences* correspondences = nullptr;
  const ScanToModel* scan_to_model = nullptr;
  std::vector<PointConstraint> points;  // in the same frame as base
};

// Operators of the model's topology, built once per stage from a rest shape.
class FieldSolver {
 public:
  // `membrane` adds a first-order term to the regulariser: with smoothing length l the field pays
  //   l^4 D^T K D + membrane * l^2 D^T S D     (K = L^T M^-1 L bending, S = -L the cotangent stiffness).
  // Where data are dense both are small against it; over a hole the membrane term dominates
  // (it falls off as 1/h^2 with the hole size h, the bending as 1/h^4), so a hole is filled by a
  // harmonic field bounded by its rim instead of one that continues the rim's slope.
  FieldSolver(const RowMatrix3d& rest, const RowMatrix3i& F, double membrane = 0.0);

  int num_vertices() const { return static_cast<int>(mass_.size()); }
  const Eigen::VectorXd& vertex_areas() const { return mass_; }
  const SparseMatrix& bilaplacian() const { return K_; }

  // Minimises the energy above for one field. smoothness_length_mm sets lambda = l^4 (the length
  // over which the field is smoothed); magnitude holds mu_i per vertex (or one value for all).
  // Thread-safe for concurrent calls (each call factorises its own matrix).
  RowMatrix3d solve(const std::vector<FieldData>& data, double smoothness_length_mm, const Eigen::VectorXd& magnitude) const;

  // A factorisation whose ordering is computed once and reused by later solves of one field
  // (the matrix pattern never changes). Not shared between threads.
  // The factorisation is CHOLMOD's simplicial Cholesky (SuiteSparse), hidden behind this handle,
  // in the order the solver computed once for the whole mesh (see rank_).
  struct Workspace {
    Workspace();
    ~Workspace();
    Workspace(Workspace&&) noexcept;
    Workspace& operator=(Workspace&&) noexcept;
    struct Factor;
    std::unique_ptr<Factor> factor;
    bool analysed = false;
    std::vector<int> support;  // the support the analysis was made for
    // Factor reuse: with reuse_tolerance > 0, a solve with the same support and smoothing length
    // as the last factorisation runs conjugate gradients preconditioned by it, from the last
    // solution, up to reuse_max_iterations steps to that relative residual; else it factorises.
    double reuse_tolerance = 0.0;
    int reuse_max_iterations = 8;
    double factored_smoothness = -1.0;
    Eigen::MatrixXd last_solution;
    int solves_reused = 0, solves_factorised = 0;
    long long back_substitutions = 0;  // solves with a factor (each for the three coordinates)
    // Where the solves through this workspace spent their time (seconds, accumulated): the
    // normal equations assembled, then the symbolic analysis (when the support changed), numeric
    // factorisation and the three back-substitutions.
    double seconds_assemble = 0.0;
    double seconds_factorise = 0.0;
    // The regulariser's pattern restricted to `pattern_support`, with each nonzero's position in
    // the full pattern: a support held over several solves is assembled by a value copy.
    std::vector<int> pattern_support;
    SparseMatrix restricted_pattern;
    std::vector<Eigen::Index> restricted_source;
    std::vector<int> restricted_slot;  // per nonzero of the full pattern: its slot in restricted_pattern, -1 if none
  };
  RowMatrix3d solve(const std::vector<FieldData>& data, double smoothness_length_mm, const Eigen::VectorXd& magnitude,
                    Workspace& workspace) const;
  // The same with the field restricted to `support` (sorted vertex indices): D is zero elsewhere,
  // so a field that lives on part of the face costs a factorisation of that part only. The
  // workspace re-analyses the pattern when the support changes. Empty support: the whole mesh.
  RowMatrix3d solve(const std::vector<FieldData>& data, double smoothness_length_mm, const Eigen::VectorXd& magnitude,
                    Workspace& workspace, const std::vector<int>& support, const RowMatrix3d* regulariser_rhs = nullptr) const;

  // The rotation-aware membrane (as-rigid-as-possible). For a field D on the rest shape P, each
  // vertex's rotation R_i takes its rest one-ring to the deformed one (P + D, Procrustes), and the
  // membrane term becomes
  //   membrane l^2 * 1/2 sum_i sum_j w_ij |d_i - d_j - (R_i - I)(p_i - p_j)|^2
  // instead of membrane l^2 D^T S D (R = I): a patch that turns with its neighbours costs nothing,
  // only stretch does. Skin no scan sees (inside the lips, under the nose) then turns with the seen
  // skin around it instead of being shifted. The matrix is the same (S); the rotations add a
  // right-hand side, so a solve with it is the global step and recomputing the rotations from its
  // result the local step. Returns that right-hand side (pass it to solve()); `rotations` (optional)
  // receives R for regulariser(). Vertices whose whole one-ring has D = 0 keep R = I.
  struct Rotations {
    std::vector<Eigen::Matrix3d> R;
  };
  RowMatrix3d rotated_membrane_rhs(const RowMatrix3d& D, double smoothness_length_mm, Rotations* rotations = nullptr) const;

  // The membrane term's pull on a field, membrane l^2 S_f D, where S_f is the cotangent stiffness
  // S with each edge's weight scaled by min(share_i, share_j) (share: one value per vertex in
  // [0, 1]; empty: all 1, i.e. membrane l^2 S D). Passed to solve() as `regulariser_rhs` for the
  // field D_prev of the last iteration, it makes the membrane regularise the step D - D_prev
  // instead of D over the edges with share 1 (RigFitOptions::stiff_fluid_membrane).
  RowMatrix3d membrane_times(const RowMatrix3d& D, double smoothness_length_mm, const std::vector<double>& share) const;

  // The regulariser's value for a field: lambda D^T K D + membrane term + sum mu_i m_i |D_i|^2; with
  // `rotations`, the membrane term is the rotation-aware one above.
  double regulariser(const RowMatrix3d& D, double smoothness_length_mm, const Eigen::VectorXd& magnitude,
                     const Rotations* rotations = nullptr) const;

  // D with its `unknown` vertices (#V flags) replaced by the regulariser's continuation of the
  // rest: the minimum of lambda D^T K D + membrane l^2 D^T S D over those vertices with every
  // other vertex held (no data, no magnitude prior). A part of the unknown skin that touches no
  // held vertex goes to zero. For skin no scan sees (RigFitOptions::corrective_continue_unseen).
  RowMatrix3d continue_field(const RowMatrix3d& D, const std::vector<bool>& unknown, double smoothness_length_mm) const;

 private:
  // The normal equations over the unknowns (the support's vertices, or all when it is empty).
  void assemble(const std::vector<FieldData>& data, double smoothness_length_mm, const Eigen::VectorXd& magnitude,
                const std::vector<int>& support, SparseMatrix& A, Eigen::MatrixXd& b, Workspace* ws = nullptr,
                const RowMatrix3d* regulariser_rhs = nullptr) const;

  SparseMatrix K_;          // L^T M^-1 L, stored on the pattern below
  SparseMatrix S_;          // -L (cotangent stiffness), stored on the same pattern
  SparseMatrix L_;          // the cotangent Laplacian itself and the rest shape (rotated_membrane_rhs)
  RowMatrix3d rest_;
  RowMatrix3d LP_;          // L rest_
  double membrane_ = 0.0;
  Eigen::VectorXd mass_;    // lumped vertex areas
  SparseMatrix pattern_;    // K + S + I with explicit entries, the fixed pattern
  // Per face of F, the slots in pattern_'s value array of its corners' couplings (row corner j,
  // column corner k at 3 j + k): a scan-to-model pair adds its 3 x 3 block there (assemble).
  RowMatrix3i F_;
  std::vector<std::array<int, 9>> face_slots_;
  // Fill-reducing order of the whole pattern (nested dissection), computed once: every support's
  // factorisation uses the order it induces on its vertices instead of ordering afresh.
  std::vector<int> rank_;   // position of each vertex in that order
};

// The data term's value for fixed correspondences: sum_c sum_i m_i w_ci |x_ci - t_ci|^2.
double data_energy(const FieldSolver& solver, const std::vector<FieldData>& data, const RowMatrix3d& D);

}  // namespace superpose::solver
