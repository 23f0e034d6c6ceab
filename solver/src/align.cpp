#include "superpose/solver/align.hpp"
#include "robust_stats.hpp"

#include "superpose/mesh/errors.hpp"
#include "superpose/mesh/geometry.hpp"
#include "superpose/mesh/parallel.hpp"
#include "superpose/mesh/topology.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <tuple>
#include <atomic>
#include <mutex>

namespace superpose::solver {

std::string to_string(IcpStop s) {
  switch (s) {
    case IcpStop::converged: return "converged";
    case IcpStop::max_iterations: return "max_iterations";
    case IcpStop::too_few_correspondences: return "too_few_correspondences";
    case IcpStop::markers_only: return "markers_only";
  }
  return "unknown";
}

RigidTransform umeyama(const std::vector<Eigen::Vector3d>& src, const std::vector<Eigen::Vector3d>& dst,
                       const std::vector<double>& weights, bool with_scale, const std::string& what) {
  const size_t n = src.size();
  if (n != dst.size() || n != weights.size()) throw InvalidInputError(what + ": point lists differ in length");
  double wsum = 0;
  for (double w : weights) wsum += std::max(0.0, w);
  size_t nonzero = 0;
  for (double w : weights) nonzero += w > 0 ? 1 : 0;
  if (nonzero < 3) throw InvalidInputError(what + ": " + std::to_string(nonzero) + " usable points; at least three are needed");
  Eigen::Vector3d ms = Eigen::Vector3d::Zero(), md = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < n; ++i) {
    ms += std::max(0.0, weights[i]) * src[i];
    md += std::max(0.0, weights[i]) * dst[i];
  }
  ms /= wsum;
  md /= wsum;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero(), css = Eigen::Matrix3d::Zero();
  double var_s = 0;
  for (size_t i = 0; i < n; ++i) {
    const double w = std::max(0.0, weights[i]) / wsum;
    const Eigen::Vector3d a = src[i] - ms, b = dst[i] - md;
    cov += w * b * a.transpose();
    css += w * a * a.transpose();
    var_s += w * a.squaredNorm();
  }
  // Collinear (or coincident) points leave a rotation about their line undetermined.
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(css);
  const Eigen::Vector3d ev = es.eigenvalues();  // ascending
  if (!(ev(2) > 0) || ev(1) < 1e-6 * ev(2))
    throw InvalidInputError(what + ": the points are collinear or coincident; the rotation is undetermined");
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(cov, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d S = Eigen::Matrix3d::Identity();
  if ((svd.matrixU() * svd.matrixV().transpose()).determinant() < 0) S(2, 2) = -1;
  RigidTransform T;
  T.rotation = svd.matrixU() * S * svd.matrixV().transpose();
  T.scale = with_scale ? (svd.singularValues().asDiagonal() * S).trace() / var_s : 1.0;
  T.translation = md - T.scale * T.rotation * ms;
  return T;
}

namespace {
using detail::median_of;
using detail::tukey_weight;

Eigen::Matrix3d skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// Rotation exp(w) about centre c followed by translation t, composed onto T.
RigidTransform apply_update(const RigidTransform& T, const Eigen::Matrix<double, 6, 1>& d, const Eigen::Vector3d& c) {
  const Eigen::Vector3d w = d.head<3>(), t = d.tail<3>();
  const double angle = w.norm();
  const Eigen::Matrix3d R = angle > 0 ? Eigen::AngleAxisd(angle, w / angle).toRotationMatrix() : Eigen::Matrix3d::Identity();
  RigidTransform U;
  U.rotation = R;
  U.translation = c - R * c + t;
  return U * T;
}

// Voxel-grid sample of the usable points: in each cell the point nearest the cell centre
// (ties by coordinates), so the sample does not depend on the order of the scan's vertices.
std::vector<int> voxel_sample(const RowMatrix3d& V, const std::vector<bool>& usable, double cell) {
  std::map<std::tuple<long, long, long>, int> best;
  for (Eigen::Index i = 0; i < V.rows(); ++i) {
    if (!usable[static_cast<size_t>(i)]) continue;
    const Eigen::Vector3d p = V.row(i).transpose();
    const auto key = std::make_tuple(static_cast<long>(std::floor(p.x() / cell)), static_cast<long>(std::floor(p.y() / cell)),
                                     static_cast<long>(std::floor(p.z() / cell)));
    const Eigen::Vector3d centre((std::get<0>(key) + 0.5) * cell, (std::get<1>(key) + 0.5) * cell, (std::get<2>(key) + 0.5) * cell);
    auto it = best.find(key);
    if (it == best.end()) {
      best.emplace(key, static_cast<int>(i));
      continue;
    }
    const Eigen::Vector3d q = V.row(it->second).transpose();
    const double dp = (p - centre).squaredNorm(), dq = (q - centre).squaredNorm();
    if (dp < dq || (dp == dq && std::lexicographical_compare(p.data(), p.data() + 3, q.data(), q.data() + 3))) it->second = static_cast<int>(i);
  }
  std::vector<int> out;
  out.reserve(best.size());
  for (const auto& [k, i] : best) out.push_back(i);
  return out;
}

std::vector<int> sample_points(const RowMatrix3d& V, const std::vector<bool>& usable, double area, int target) {
  // Choose the cell so that about `target` cells are occupied; refine once on the count.
  double cell = std::sqrt(std::max(area, 1e-12) / std::max(1, target));
  std::vector<int> s = voxel_sample(V, usable, cell);
  if (!s.empty()) {
    cell *= std::sqrt(static_cast<double>(s.size()) / target);
    s = voxel_sample(V, usable, cell);
  }
  return s;
}
}  // namespace

RigidTransform align_markers(const MarkerSet& scan, const MarkerSet& neutral, const std::string& scan_name,
                             const MarkerAlignOptions& options, std::vector<double>* marker_weights) {
  std::vector<Eigen::Vector3d> src, dst;
  for (const auto& name : rigid_marker_names(scan, neutral)) {
    src.push_back(scan.at(name));
    dst.push_back(neutral.at(name));
  }
  const std::string what = "scan '" + scan_name + "': markers shared with the neutral";
  if (src.size() < 3)
    throw InvalidInputError(what + ": " + std::to_string(src.size()) + " found; at least three are needed");
  std::vector<double> w(src.size(), 1.0);
  RigidTransform T = umeyama(src, dst, w, options.with_scale, what);
  // Reweight: markers on skin that moved get low weight (needs at least 4 markers to mean anything).
  for (int it = 0; it < options.robust_iterations && src.size() >= 4; ++it) {
    std::vector<double> res(src.size());
    for (size_t i = 0; i < src.size(); ++i) res[i] = (T.apply(src[i]) - dst[i]).norm();
    const double c = std::max(options.robust_scale_floor_mm, 3.0 * 1.4826 * median_of(res));
    int kept = 0;
    for (size_t i = 0; i < src.size(); ++i) {
      w[i] = std::max(tukey_weight(res[i], c), 1e-3);
      kept += w[i] > 0.1 ? 1 : 0;
    }
    if (kept < 3) break;
    try {
      T = umeyama(src, dst, w, options.with_scale, what);
    } catch (const InvalidInputError&) {
      break;  // the reweighted set became degenerate; keep the previous estimate
    }
  }
  if (marker_weights) *marker_weights = w;
  return T;
}

AlignmentTarget::AlignmentTarget(const Mesh& neutral_scan, const MarkerSet& neutral_markers, int border_rings)
    : mesh_(neutral_scan), markers_(neutral_markers) {
  if (mesh_.num_faces() == 0) throw InvalidInputError("neutral scan: no faces");
  if (!mesh_.has_normals()) compute_normals(mesh_);
  tree_ = std::make_unique<KdTree>(mesh_.V);
  excluded_ = dilate(boundary_vertices(mesh_.num_vertices(), mesh_.F), mesh_.F, border_rings);
  spacing_ = median_edge_length(mesh_.V, mesh_.F);
  std::vector<bool> usable(excluded_.size());
  for (size_t i = 0; i < usable.size(); ++i) usable[i] = !excluded_[i];
  const auto s = sample_points(mesh_.V, usable, surface_area(mesh_.V, mesh_.F), 2000);
  face_points_.resize(static_cast<Eigen::Index>(s.size()), 3);
  for (size_t i = 0; i < s.size(); ++i) face_points_.row(static_cast<Eigen::Index>(i)) = mesh_.V.row(s[i]);
}

namespace {
void icp_refine(const Scan& scan, const AlignmentTarget& target, const RigidTransform& initial, const AlignOptions& options,
                AlignmentResult& res);
}  // namespace

AlignmentResult align_scan(const Scan& scan, const AlignmentTarget& target, const AlignOptions& options) {
  AlignmentResult res;
  res.name = scan.name;
  if (scan.mesh.num_faces() == 0 || scan.mesh.num_vertices() < 3)
    throw InvalidInputError("scan '" + scan.name + "': empty mesh, nothing to align");
  std::vector<double> mw;
  res.marker_transform = align_markers(scan.markers, target.markers(), scan.name, options.markers, &mw);
  for (const auto& n : rigid_marker_names(scan.markers, target.markers())) res.markers_used.push_back(n);
  res.scan_to_neutral = res.marker_transform;
  res.marker_weights = mw;
  if (!options.refine_with_icp) {
    res.stop = IcpStop::markers_only;
    return res;
  }
  icp_refine(scan, target, res.marker_transform, options, res);
  return res;
}

AlignmentResult refine_alignment(const Scan& scan, const AlignmentTarget& target, const RigidTransform& initial,
                                 const AlignOptions& options) {
  AlignmentResult res;
  res.name = scan.name;
  if (scan.mesh.num_faces() == 0 || scan.mesh.num_vertices() < 3)
    throw InvalidInputError("scan '" + scan.name + "': empty mesh, nothing to align");
  res.marker_transform = initial;
  res.scan_to_neutral = initial;
  for (const auto& n : rigid_marker_names(scan.markers, target.markers())) res.markers_used.push_back(n);
  icp_refine(scan, target, initial, options, res);
  return res;
}

namespace {
void icp_refine(const Scan& scan, const AlignmentTarget& target, const RigidTransform& initial, const AlignOptions& options,
                AlignmentResult& res) {
  const IcpOptions& io = options.icp;
  const RowMatrix3d& face = target.face_points();
  const Mesh& sm = scan.mesh;
  RowMatrix3d scan_normals = sm.has_normals() ? sm.N : vertex_normals(sm.V, sm.F);
  const std::vector<bool> border = dilate(boundary_vertices(sm.num_vertices(), sm.F), sm.F, io.border_rings);
  std::vector<bool> usable(border.size());
  for (size_t i = 0; i < usable.size(); ++i) usable[i] = !border[i] && scan_normals.row(static_cast<Eigen::Index>(i)).squaredNorm() > 0.5;
  const double area = surface_area(sm.V, sm.F);
  const Mesh& tm = target.mesh();
  const double cos_max = std::cos(io.max_normal_angle_deg * M_PI / 180.0);

  // Markers in both frames.
  std::vector<Eigen::Vector3d> msrc, mdst;
  for (const auto& n : res.markers_used) {
    msrc.push_back(scan.markers.at(n));
    mdst.push_back(target.markers().at(n));
  }

  RigidTransform T = initial;
  double window = io.initial_window_mm;
  int total_iterations = 0;
  IcpStop stop = IcpStop::max_iterations;
  bool flip_checked = false;
  double sign = 1.0;
  Eigen::Matrix<double, 6, 6> H_final = Eigen::Matrix<double, 6, 6>::Zero();
  Eigen::Vector3d c_final = Eigen::Vector3d::Zero();
  double rms = 0, inlier_fraction = 0;
  double noise = 0;  // the residuals' robust spread about their neighbourhood means: the scans' noise
  std::vector<double> marker_w(msrc.size(), 0.0), marker_r(msrc.size(), 0.0);
  RowMatrix3d last_samples;
  Eigen::VectorXd last_weights;

  const size_t levels = std::min(io.level_samples.size(), io.level_iterations.size());
  for (size_t level = 0; level < levels; ++level) {
    const std::vector<int> samples = sample_points(sm.V, usable, area, io.level_samples[level]);
    const int ns = static_cast<int>(samples.size());
    if (ns < 10) {
      stop = IcpStop::too_few_correspondences;
      break;
    }
    RowMatrix3d P(ns, 3), NP(ns, 3);
    for (int i = 0; i < ns; ++i) {
      P.row(i) = sm.V.row(samples[static_cast<size_t>(i)]);
      NP.row(i) = scan_normals.row(samples[static_cast<size_t>(i)]);
    }
    // Neighbourhoods among the samples, in the scan's own frame (fixed for the level).
    const KdTree sample_tree(P);
    const int k = std::min(io.neighbourhood_size, ns);
    std::vector<int> nbr(static_cast<size_t>(ns) * static_cast<size_t>(k));
    {
      std::vector<int> idx;
      std::vector<double> d2;
      for (int i = 0; i < ns; ++i) {
        sample_tree.knn(P.row(i).transpose(), k, idx, d2);
        for (int j = 0; j < k; ++j) nbr[static_cast<size_t>(i) * static_cast<size_t>(k) + static_cast<size_t>(j)] = j < static_cast<int>(idx.size()) ? idx[static_cast<size_t>(j)] : i;
      }
    }
    std::vector<int> corr;
    std::vector<double> d2;
    std::vector<double> r(static_cast<size_t>(ns)), s(static_cast<size_t>(ns)), w(static_cast<size_t>(ns));
    std::vector<int> nmean(static_cast<size_t>(ns), 1);  // how many residuals each neighbourhood mean averages
    std::vector<char> valid(static_cast<size_t>(ns));
    for (int it = 0; it < io.level_iterations[level]; ++it) {
      ++total_iterations;
      const RowMatrix3d X = T.apply(P);
      const RowMatrix3d NX = T.apply_to_normals(NP);
      target.tree().nearest_all(X, corr, d2, 1);
      if (!flip_checked) {
        std::vector<double> dots;
        for (int i = 0; i < ns; ++i)
          if (corr[static_cast<size_t>(i)] >= 0 && d2[static_cast<size_t>(i)] < io.max_distance_mm * io.max_distance_mm)
            dots.push_back(NX.row(i).dot(tm.N.row(corr[static_cast<size_t>(i)])));
        if (!dots.empty() && median_of(dots) < 0) {
          sign = -1.0;
          res.normals_flipped = true;
        }
        flip_checked = true;
      }
      int nvalid = 0;
      for (int i = 0; i < ns; ++i) {
        const int j = corr[static_cast<size_t>(i)];
        bool ok = j >= 0 && !target.excluded()[static_cast<size_t>(j)] && d2[static_cast<size_t>(i)] < io.max_distance_mm * io.max_distance_mm;
        if (ok) ok = sign * NX.row(i).dot(tm.N.row(j)) > cos_max;
        valid[static_cast<size_t>(i)] = ok ? 1 : 0;
        if (ok) {
          r[static_cast<size_t>(i)] = tm.N.row(j).dot(X.row(i) - tm.V.row(j));
          ++nvalid;
        }
      }
      if (nvalid < 12) {
        stop = IcpStop::too_few_correspondences;
        break;
      }
      // Neighbourhood means of the signed residuals: coherent motion stands out of the noise.
      std::vector<double> absr;
      absr.reserve(static_cast<size_t>(nvalid));
      for (int i = 0; i < ns; ++i) {
        if (!valid[static_cast<size_t>(i)]) continue;
        double sum = 0;
        int cnt = 0;
        for (int q = 0; q < k; ++q) {
          const int jn = nbr[static_cast<size_t>(i) * static_cast<size_t>(k) + static_cast<size_t>(q)];
          if (valid[static_cast<size_t>(jn)]) {
            sum += r[static_cast<size_t>(jn)];
            ++cnt;
          }
        }
        s[static_cast<size_t>(i)] = cnt > 0 ? sum / cnt : r[static_cast<size_t>(i)];
        nmean[static_cast<size_t>(i)] = std::max(cnt, 1);
        if (std::abs(s[static_cast<size_t>(i)]) < window) absr.push_back(std::abs(r[static_cast<size_t>(i)] - s[static_cast<size_t>(i)]));
      }
      // Robust noise scale from the points in the current static window.
      const double sigma = std::max(1e-4, 1.4826 * median_of(absr));
      noise = sigma;
      const double c_point = std::max(io.point_scale_factor * sigma, 1e-3);
      const double sigma2 = sigma * sigma;
      // Normal equations around the centroid of the weighted points (conditioning).
      Eigen::Vector3d c = Eigen::Vector3d::Zero();
      double wsum = 0;
      for (int i = 0; i < ns; ++i) {
        w[static_cast<size_t>(i)] = 0;
        if (!valid[static_cast<size_t>(i)]) continue;
        // The static window, never narrower than the noise of this point's neighbourhood mean.
        const double se = sigma / std::sqrt(static_cast<double>(nmean[static_cast<size_t>(i)]));
        const double wi = tukey_weight(r[static_cast<size_t>(i)] - s[static_cast<size_t>(i)], c_point) *
                          tukey_weight(s[static_cast<size_t>(i)], std::max(window, io.window_noise_factor * se));
        w[static_cast<size_t>(i)] = wi;
        c += wi * X.row(i).transpose();
        wsum += wi;
      }
      if (wsum < 6) {
        stop = IcpStop::too_few_correspondences;
        break;
      }
      c /= wsum;
      Eigen::Matrix<double, 6, 6> H = Eigen::Matrix<double, 6, 6>::Zero();
      Eigen::Matrix<double, 6, 1> g = Eigen::Matrix<double, 6, 1>::Zero();
      double wr2 = 0;
      int inliers = 0;
      for (int i = 0; i < ns; ++i) {
        const double wi = w[static_cast<size_t>(i)];
        if (wi <= 0) continue;
        const Eigen::Vector3d n = tm.N.row(corr[static_cast<size_t>(i)]).transpose();
        Eigen::Matrix<double, 6, 1> J;
        J.head<3>() = (X.row(i).transpose() - c).cross(n);
        J.tail<3>() = n;
        const double ri = r[static_cast<size_t>(i)];
        H += (wi / sigma2) * J * J.transpose();
        g += (wi / sigma2) * J * ri;
        wr2 += wi * ri * ri;
        inliers += wi > 0.5 ? 1 : 0;
      }
      // Markers, weighted by their agreement with the surface alignment.
      if (io.use_markers && msrc.size() >= 3) {
        std::vector<double> mres(msrc.size());
        for (size_t m = 0; m < msrc.size(); ++m) mres[m] = (T.apply(msrc[m]) - mdst[m]).norm();
        const double msigma = std::max(io.marker_sigma_floor_mm, 1.4826 * median_of(mres) / std::sqrt(3.0));
        for (size_t m = 0; m < msrc.size(); ++m) {
          const Eigen::Vector3d xm = T.apply(msrc[m]);
          const Eigen::Vector3d e = xm - mdst[m];
          const double wm = tukey_weight(mres[m], 4.0 * msigma);
          marker_w[m] = wm;
          marker_r[m] = mres[m];
          if (wm <= 0) continue;
          Eigen::Matrix<double, 3, 6> J;
          J.leftCols<3>() = -skew(xm - c);
          J.rightCols<3>() = Eigen::Matrix3d::Identity();
          H += (wm / (msigma * msigma)) * J.transpose() * J;
          g += (wm / (msigma * msigma)) * J.transpose() * e;
        }
      }
      const Eigen::Matrix<double, 6, 1> delta = H.ldlt().solve(-g);
      if (!delta.allFinite()) {
        stop = IcpStop::too_few_correspondences;
        break;
      }
      const RigidTransform Tn = apply_update(T, delta, c);
      const double moved = transform_difference(Tn, T, face).max;
      T = Tn;
      H_final = H;
      c_final = c;
      rms = std::sqrt(wr2 / wsum);
      inlier_fraction = static_cast<double>(inliers) / ns;
      last_samples = P;
      last_weights = Eigen::Map<const Eigen::VectorXd>(w.data(), ns);
      const bool annealed = window <= io.final_window_mm * 1.0001;
      window = std::max(io.final_window_mm, window * io.anneal);
      if (annealed && moved < io.convergence_mm) {
        stop = IcpStop::converged;
        break;
      }
      stop = IcpStop::max_iterations;
      check_interrupt();
    }
    if (stop == IcpStop::too_few_correspondences) break;
  }

  res.iterations = total_iterations;
  res.stop = stop;
  if (stop == IcpStop::too_few_correspondences) {
    res.scan_to_neutral = res.marker_transform;
    res.flags.push_back("ICP found too few correspondences (does the scan overlap the neutral?); markers-only pose kept");
  } else {
    res.scan_to_neutral = T;
  }
  res.rms_mm = rms;
  res.inlier_fraction = inlier_fraction;
  res.noise_mm = noise;
  res.sample_points = last_samples;
  res.sample_weights = last_weights;
  res.marker_weights = marker_w;
  res.marker_residuals_mm = marker_r;
  res.marker_shift_mm = transform_difference(res.scan_to_neutral, res.marker_transform, face).mean;
  // Pose covariance = H^-1 (H already divides by the noise variances). Report the RMS 1-sigma
  // displacement over the face and the eigenvalues with rotations expressed at the head's radius.
  if (H_final.allFinite() && H_final.trace() > 0) {
    Eigen::FullPivLU<Eigen::Matrix<double, 6, 6>> lu(H_final);
    double var_sum = 0;
    if (lu.isInvertible()) {
      const Eigen::Matrix<double, 6, 6> C = lu.inverse();
      for (Eigen::Index i = 0; i < face.rows(); ++i) {
        Eigen::Matrix<double, 3, 6> J;
        J.leftCols<3>() = -skew(face.row(i).transpose() - c_final);
        J.rightCols<3>() = Eigen::Matrix3d::Identity();
        var_sum += (J * C * J.transpose()).trace();
      }
      res.uncertainty_mm = std::sqrt(var_sum / std::max<Eigen::Index>(1, face.rows()));
    } else {
      res.uncertainty_mm = std::numeric_limits<double>::infinity();
    }
    double radius = 0;
    for (Eigen::Index i = 0; i < face.rows(); ++i) radius += (face.row(i).transpose() - c_final).squaredNorm();
    radius = std::sqrt(radius / std::max<Eigen::Index>(1, face.rows()));
    Eigen::Matrix<double, 6, 1> sc;
    sc << 1 / radius, 1 / radius, 1 / radius, 1, 1, 1;
    const Eigen::Matrix<double, 6, 6> Hs = sc.asDiagonal() * H_final * sc.asDiagonal();
    res.information_eigenvalues = Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, 6, 6>>(Hs).eigenvalues();
  }
  char buf[256];
  if (res.stop != IcpStop::too_few_correspondences) {
    if (res.inlier_fraction < io.flag_min_inlier_fraction) {
      std::snprintf(buf, sizeof buf, "too few inliers (%.0f %% of the sampled surface is consistent with the neutral)", 100 * res.inlier_fraction);
      res.flags.push_back(buf);
    }
    if (res.rms_mm > std::max(io.flag_max_rms_mm, io.flag_rms_noise_ratio * res.noise_mm)) {
      std::snprintf(buf, sizeof buf, "residual too high (%.3f mm RMS on the static region, %.1f times the scans' noise there)",
                    res.rms_mm, res.rms_mm / std::max(res.noise_mm, 1e-6));
      res.flags.push_back(buf);
    }
    if (res.marker_shift_mm > io.flag_max_marker_shift_mm) {
      std::snprintf(buf, sizeof buf, "ICP moved %.2f mm away from the marker alignment (markers moved or wrong, or too little still skin in the scan "
                    "to hold its pose: check this capture's pose)", res.marker_shift_mm);
      res.flags.push_back(buf);
    }
    if (res.uncertainty_mm > io.flag_uncertainty_mm) {
      std::snprintf(buf, sizeof buf, "weakly constrained pose (%.3f mm 1-sigma over the face)", res.uncertainty_mm);
      res.flags.push_back(buf);
    }
  }
}
}  // namespace

std::vector<AlignmentResult> align_scans(const std::vector<Scan>& scans, const Scan& neutral, const AlignOptions& options,
                                         const std::function<void(int, int, const std::string&)>& progress) {
  const AlignmentTarget target(neutral.mesh, neutral.markers, options.icp.border_rings);
  std::vector<AlignmentResult> out(scans.size());
  std::atomic<int> done{0};
  std::mutex m;
  parallel_for(static_cast<int>(scans.size()), options.threads, [&](int i) {
    check_interrupt();
    out[static_cast<size_t>(i)] = align_scan(scans[static_cast<size_t>(i)], target, options);
    const int d = ++done;
    if (progress) {
      std::lock_guard<std::mutex> lock(m);
      progress(d, static_cast<int>(scans.size()), scans[static_cast<size_t>(i)].name);
    }
  });
  // A capture whose static skin scatters about the neutral far more than the others' does (the
  // same scanner, the same noise): fine-grained misfit the coherent-motion window cannot take for
  // motion, e.g. another person's skin texture, a deformed or badly merged scan.
  std::vector<double> noise;
  for (const auto& r : out)
    if (r.stop != IcpStop::too_few_correspondences && r.noise_mm > 0) noise.push_back(r.noise_mm);
  if (noise.size() >= 3 && options.icp.flag_noise_ratio > 0) {
    const double typical = median_of(noise);
    for (auto& r : out)
      if (r.stop != IcpStop::too_few_correspondences && r.noise_mm > options.icp.flag_noise_ratio * typical) {
        char buf[256];
        std::snprintf(buf, sizeof buf,
                      "its static skin scatters %.3f mm about the neutral, %.1f times the other captures' median (%.3f mm): "
                      "a different surface (another person, a deformed or badly merged scan)?",
                      r.noise_mm, r.noise_mm / typical, typical);
        r.flags.push_back(buf);
      }
  }
  return out;
}

}  // namespace superpose::solver
