// The version of what a fit produces from given inputs and options.
//
// `superpose batch` records it with every rig (OUT_ROOT/<actor>/.superpose-input-hash) and refits
// every actor when it changes; rebuilding the binary without changing it does not refit anything.
// Bump it (the date of the change, and a counter for that day) with any change that alters fitted
// vertices beyond rounding, the files or fields a rig folder holds, or the default of an option
// that changes a fit. Changes that leave results as they were (speed, messages, refactoring) keep it.
// 2026-12-14.2: combination captures re-posed only where their static region was small; local
// supports for the scan-to-model pull; interference suggestions against the capture's own misfit.
// 2026-12-14.3: rig.json records activation_flags and dropped_captures.
// 2026-12-14.4: rig.json records identity_flags; --drop-bad also leaves out the captures they name.
// 2026-12-14.5: membrane term in the neutral and field regularisers; one corrective sweep.
// 2026-12-14.6: the muscle/corrective stiff phase for sliding skin (from 20 mm, point-to-point, a
// robust scale annealed with the smoothing, up to 20 Anderson-accelerated iterations per level,
// factorisations reused); supports grow from the residuals too and are never empty.
// 2026-12-14.7: the neutral fit runs up to 10 ICP iterations per stage (was 3).
// 2026-12-14.8: simplicial instead of supernodal Cholesky for the field solves (the same system,
// rounded differently: a few iterations more or fewer, scores within 0.004 mm); rig.json records
// fit.symmetry_weight.
// 2026-12-14.9: the field solves' fill-reducing order is computed once per template (nested
// dissection) and induced on every support (rounding only: scores within 0.003 mm).
// 2026-12-14.10: declared correctives judged against their standard error (scan-side noise over
// the overlap's samples); rig.json records residuals.scan_noise_sigma_mm, interference[].threshold_mm
// and fit.joint_refinement.
// 2026-12-14.11: the alignment's static-skin window is floored by the standard error of the
// neighbourhood mean it judges (IcpOptions::window_noise_factor): every pose and so every fitted
// vertex changes (ict-dev pose error median 0.043 -> 0.036 mm; with 0.3 mm noise 0.176 -> 0.078).
// align_scans flags a capture whose static skin scatters 1.5 times the session's median.
// 2026-12-14.12: template skin beyond a field's scans at the outer border gets no data and is held
// at zero (RigFitOptions::ignore_unobserved): ict-dev AU01_L no longer moves the back of the head.
// 2026-12-15.1: the fields' model -> scan pairs pass a reciprocity test (CorrespondenceOptions::
// reciprocal_ratio): skin no scan sees is not pulled onto the scan of the skin in front of it;
// rig.json records stray_motion_flags (solver::check_stray_motion).
// 2026-12-15.2: the neutral refinement centres its window over the neutral scan's holes on the
// captures' consensus, with the reciprocity test (RigFitOptions::neutral_hole_consensus).
// 2026-12-15.3: the stiff phase's membrane regularises each step over seen skin
// (RigFitOptions::stiff_fluid_membrane), and correctives get the stiff phase too
// (RigFitOptions::corrective_stiff_phase).
#pragma once

namespace superpose::solver {

// 2026-12-15.4: skin motion along the surface from shape images (optical flow of curvature
//   images) pulls the muscles and correctives (RigFitOptions::flow_weight).
// 2026-12-20.1: a corrective lives where any two of its members move (RigFitOptions::
//   overlap_members = 2), and the correctives' fits no longer take the flow's targets
//   (flow_correctives off), smoothed over 2 mm instead of 1 (corrective_smoothness_mm); rig.json
//   records fit.corrective_overlap_members.
// 2026-12-20.2: the neutral refinement smooths over 5 times the scans' noise where that is longer
//   than 0.8 mm (RigFitOptions::neutral_smoothness_per_noise; sessions as noisy as ict-dev are
//   unchanged); rig.json records fit.neutral_refinement.
// 2026-12-20.3: the scans' borders pull the fit: the ring at a scan's border and the next one are
//   no longer left out of the scan-to-model pull; a ring rougher than the scan's inside weighs by
//   its noise instead (check_scan_border); rig.json records scan_border_rings.
// 2026-12-20.4: a scan point whose closest model skin faces away from it (or is the model's
//   border) pulls, point to point, the closest model skin that faces its way, within 10 mm of the
//   template's eye and mouth openings (CorrespondenceOptions::facing_search and facing_reach_mm, on
//   for the muscle and corrective fields).
// 2026-12-20.5: a muscle whose fit moves skin apart from its action (check_stray_motion) is fitted
//   again without its captures' flow targets within two rings of that patch
//   (RigFitOptions::refit_stray_flow).
// 2026-12-20.6: such a muscle is fitted again with every stray patch and two rings around it held
//   still (no data there, the outside_magnitude prior; RigFitOptions::refit_stray_motion, which
//   replaces refit_stray_flow), and the stray check's main patch is the one holding the most motion,
//   not the one holding the largest displacement (a single vertex spiking past the action's peak
//   made the action itself look stray).
// 2026-12-20.7: the model-to-scan closest points of the neutral fit, the neutral's refinement and
//   the fields are lifted off the scan's flat triangle by half the chord's sagitta at the model's
//   mean curvature (CorrespondenceOptions::chord_lift, mean_curvature).
// 2026-12-21.1: the flow's targets only on the face regions (RigFitOptions::flow_face_only): the
//   muscles no longer follow flow predictions on the neck, the scalp or the sides of the head.
// 2026-12-21.2: the correctives' fits take their captures' flow targets again, those within half
//   the motion of the members' sum (RigFitOptions::flow_correctives, corrective_flow_share).
// 2026-12-21.3: scans much denser than the template are reduced to a working spacing as they are
// read (io::LoadOptions::scan_spacing, --scan-spacing); rig.json records fit.scan_spacing. Rigs of
// the bundled datasets and of any scans coarser than that spacing are unchanged.
// 2026-12-21.4: auto reads every sample of a scan within 1.2 times its share of a 3M-vertex
// session budget (io::LoadOptions::scan_vertex_budget), and reduces a scan past that to its share;
// a given --scan-spacing S reduces every scan with shorter edges. Rigs of sessions within the
// budget whose scans 21.3 reduced now use every sample.
// 2026-12-21.5: in the muscle and corrective fits every scan vertex pulls the model while a scan
// has fewer than 8 vertices a template vertex (RigFitOptions::scan_to_model_stride 0, from the
// scan's density; was every second vertex whatever the density).
// 2026-12-21.6: a stiff level of the muscle and corrective fits ends once 95 % of the field moved
// less than 0.005 mm in an iteration (RigFitOptions::level_convergence_mm; was 0.01).
// 2026-12-24.1: two corrective sweeps by default (RigFitOptions::corrective_sweeps; was one), the
// second from every capture that activates a corrective, without the stiff phase.
// 2026-12-24.2: a combination whose alignment lies more than 1.5 mm from its markers' pose is
// re-posed against its members whatever its static share (RigFitOptions::repose_far_from_markers);
// the bundled datasets have none, so their rigs are unchanged.
// 2026-12-24.3: a brow action's fill within 10 mm of an eye opening, where none of its captures
// sees the skin, is held towards zero (RigFitOptions::lid_anchor_reach_mm / _magnitude).
// 2026-12-24.4: in the corrective sweeps after the first, each corrective's motion along the skin
//   is pulled towards the share of its base's that its normal part takes back (RigFitOptions::
//   corrective_attenuation_weight 0.3, corrective_attenuation).
// 2026-12-24.5: the attenuation prior's target follows the corrective as it is fitted
//   (RigFitOptions::corrective_attenuation_follows_fit), its weight is 0.5 (was 0.3), and three
//   corrective sweeps by default (corrective_sweeps; was two).
// 2026-12-24.6: the report in a rig folder gains the share of the face no capture covers
//   (report.json summary unseen_share, unseen_share_by_region; a note; its render in report.html).
//   Fitted vertices are as they were.
// 2026-12-25.1: the correctives' attenuation prior also models skin bunching out of the surface
//   where the members overlap (RigFitOptions::corrective_bulge_term) and predicts a corrective's
//   motion across the skin where its captures have no data (corrective_model_in_holes); rig.json
//   `fit` records both, and `fit.fields.correctives[].attenuation` each prior's beta, gamma, r^2.
// 2026-12-25.2: the muscles' and correctives' membrane share is 0.2 (RigFitOptions::field_membrane;
//   was 0.3); rig.json `fit` records it.
// 2026-12-25.3: both directions' chords at their full sagitta in every fit: the scan-to-model
//   pairs are taken to the skin through the model triangle's corners (CorrespondenceOptions::
//   model_chord_lift 1, curvature_into_border), and the scan's chords are lifted by the whole
//   sagitta (chord_lift 1, was 0.5).
// 2026-12-25.4: each corrective on the skin no capture's scan sees is the regulariser's
//   continuation of the rest of it (RigFitOptions::corrective_continue_unseen); rig.json `fit`
//   records it with the number of such template vertices.
inline constexpr const char* kFitResultsVersion = "2026-12-25.4";

}  // namespace superpose::solver
