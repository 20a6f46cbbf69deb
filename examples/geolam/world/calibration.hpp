#pragma once
// How many pixels of a rendered robot frame the capture funnel spans: the
// measure the camera, the resolution and the funnel are chosen by (a policy
// that reads frames can only be as precise as the frame lets it see).
//
// At a point p where the end effector would grasp (the bowl's base centre on
// the table plus the grasp height), a world offset of r along one axis moves
// the projected point by some number of pixels of a W×H frame; the span of a
// funnel radius is the smaller of the moves to +r and to −r. The region swept
// is where layouts put the bowl (robot_scene.hpp's start region), on a grid.
#include <algorithm>
#include <cmath>
#include <limits>

#include "capture_funnel.hpp"
#include "render.hpp"
#include "robot_scene.hpp"
#include "robot_sim.hpp"
#include "scene.hpp"

namespace geolam {

// Pixels a W×H frame of `camera` moves the image of `p` when p moves by
// `offset` (the smaller of +offset and −offset); 0 if p is behind the camera.
inline double pixel_span(const Camera& camera, int width, int height, const Vec3& p, const Vec3& offset) {
  double u0, v0;
  if (!project(camera, p, &u0, &v0, nullptr)) return 0.0;
  double span = std::numeric_limits<double>::infinity();
  for (double s : {1.0, -1.0}) {
    double u, v;
    if (!project(camera, p + s * offset, &u, &v, nullptr)) return 0.0;
    span = std::min(span, std::hypot((u - u0) * width, (v - v0) * height));
  }
  return span;
}

struct FunnelPixels {
  double pads_px = std::numeric_limits<double>::infinity();     // least span of the pads' radius (world x)
  double closing_px = std::numeric_limits<double>::infinity();  // least span of the closing radius (world y)
  // Centimetres per pixel along x and along y at grasp height, least and most over the region.
  double cm_per_px_min = std::numeric_limits<double>::infinity(), cm_per_px_max = 0.0;
  Vec3 worst = Vec3::Zero();  // where the narrower span is least
  double narrow_px() const { return std::min(pads_px, closing_px); }
};

// The spans of `funnel` over a grid×grid sweep of the bowl's start region
// (corners included), with the grasp point `grasp_height` above the table.
inline FunnelPixels funnel_pixels(const Camera& camera, int width, int height, const CaptureFunnel& funnel,
                                  double grasp_height, int grid = 33) {
  FunnelPixels out;
  double worst = std::numeric_limits<double>::infinity();
  for (int i = 0; i < grid; ++i)
    for (int j = 0; j < grid; ++j) {
      const double x = robot_detail::kRegionX * (2.0 * i / (grid - 1) - 1.0);
      const double y = robot_detail::kRegionY * (2.0 * j / (grid - 1) - 1.0);
      const Vec3 p(x, y, grasp_height);
      const double px = pixel_span(camera, width, height, p, Vec3(funnel.pads, 0, 0));
      const double py = pixel_span(camera, width, height, p, Vec3(0, funnel.closing, 0));
      out.pads_px = std::min(out.pads_px, px);
      out.closing_px = std::min(out.closing_px, py);
      for (double cm : {100.0 * funnel.pads / px, 100.0 * funnel.closing / py}) {
        out.cm_per_px_min = std::min(out.cm_per_px_min, cm);
        out.cm_per_px_max = std::max(out.cm_per_px_max, cm);
      }
      if (std::min(px, py) < worst) {
        worst = std::min(px, py);
        out.worst = p;
      }
    }
  return out;
}

// Where the start region lies in the frame (normalized image coordinates,
// least and most): widened by `margin` on the table (the largest object's
// radius), and its corners at `lift` above it (the gripper over a goal).
struct RegionView {
  double u_lo = 1, u_hi = 0, v_lo = 1, v_hi = 0;
};

inline RegionView region_view(const Camera& camera, double margin = 0.08, double lift = 0.2) {
  RegionView r;
  for (double sx : {-1.0, 1.0})
    for (double sy : {-1.0, 1.0})
      for (double z : {0.0, lift}) {
        const double m = z > 0 ? 0.0 : margin;
        double u = 0.5, v = 0.5;
        project(camera, Vec3(sx * (robot_detail::kRegionX + m), sy * (robot_detail::kRegionY + m), z), &u, &v,
                nullptr);
        r.u_lo = std::min(r.u_lo, u);
        r.u_hi = std::max(r.u_hi, u);
        r.v_lo = std::min(r.v_lo, v);
        r.v_hi = std::max(r.v_hi, v);
      }
  return r;
}

// The narrowest funnel and the lowest grasp height over `layouts` in-domain
// and as many out-of-domain layouts (seeds 0..layouts−1): the funnel depends
// on the bowl, and the sweep must hold for every bowl a layout can draw.
struct WorstFunnel {
  CaptureFunnel funnel;
  double grasp_height = 0.0;
};

inline WorstFunnel worst_funnel(const RobotPhysics& physics, int layouts = 500) {
  WorstFunnel w;
  w.funnel.pads = w.funnel.closing = w.grasp_height = std::numeric_limits<double>::infinity();
  RobotSceneConfig c;
  c.physics = physics;
  RobotSim sim;
  for (Domain d : {Domain::InDomain, Domain::OutOfDomain})
    for (int s = 0; s < layouts; ++s) {
      c.domain = d;
      sim.reset(c, static_cast<uint64_t>(s));
      const CaptureFunnel f = sim.funnel();
      w.funnel.pads = std::min(w.funnel.pads, f.pads);
      w.funnel.closing = std::min(w.funnel.closing, f.closing);
      w.grasp_height = std::min(w.grasp_height, sim.grasp_height());
    }
  return w;
}

}  // namespace geolam
