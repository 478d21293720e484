//! The robot's surroundings: rectangular bounds and obstacles, and the collision test of the
//! true robot, a disc of radius `base_diameter / 2`.
//!
//! A disc at `c` with radius `rho` collides with an axis-aligned box when the distance from `c`
//! to the box (its closest point) is below `rho`, with a circle of radius `R` when
//! `|c - center| < rho + R`, and with the bounds when it is not inside them
//! (`min + rho <= c <= max - rho`).

use crate::config::{EnvironmentConfig, Vec2};

/// An obstacle in the plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obstacle {
    /// Axis-aligned box: centre and half-extents.
    Box { cx: f64, cy: f64, hx: f64, hy: f64 },
    /// Circle: centre and radius.
    Circle { cx: f64, cy: f64, r: f64 },
}

impl Obstacle {
    /// Distance from `(x, y)` to the obstacle (0 inside).
    #[inline]
    pub fn distance(&self, x: f64, y: f64) -> f64 {
        match *self {
            Obstacle::Box { cx, cy, hx, hy } => {
                let dx = ((x - cx).abs() - hx).max(0.0);
                let dy = ((y - cy).abs() - hy).max(0.0);
                dx.hypot(dy)
            }
            Obstacle::Circle { cx, cy, r } => ((x - cx).hypot(y - cy) - r).max(0.0),
        }
    }
}

/// Bounds and obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub min: Vec2,
    pub max: Vec2,
    pub obstacles: Vec<Obstacle>,
}

impl World {
    pub fn from_config(env: &EnvironmentConfig) -> Self {
        let obstacles = env
            .obstacles
            .iter()
            .map(|o| match (o.size, o.radius) {
                (Some(s), _) => Obstacle::Box {
                    cx: o.center.x,
                    cy: o.center.y,
                    hx: 0.5 * s.x,
                    hy: 0.5 * s.y,
                },
                (None, r) => Obstacle::Circle {
                    cx: o.center.x,
                    cy: o.center.y,
                    r: r.unwrap_or(0.0),
                },
            })
            .collect();
        Self {
            min: env.min,
            max: env.max,
            obstacles,
        }
    }

    /// Whether a disc of `radius` at `(x, y)` leaves the bounds.
    #[inline]
    pub fn out_of_bounds(&self, x: f64, y: f64, radius: f64) -> bool {
        !(x - radius >= self.min.x
            && x + radius <= self.max.x
            && y - radius >= self.min.y
            && y + radius <= self.max.y)
    }

    /// Whether a disc of `radius` at `(x, y)` overlaps an obstacle.
    #[inline]
    pub fn hits_obstacle(&self, x: f64, y: f64, radius: f64) -> bool {
        self.obstacles.iter().any(|o| o.distance(x, y) < radius)
    }

    /// Whether the disc collides with anything (obstacle or bounds).
    #[inline]
    pub fn collides(&self, x: f64, y: f64, radius: f64) -> bool {
        self.out_of_bounds(x, y, radius) || self.hits_obstacle(x, y, radius)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> World {
        World {
            min: Vec2 { x: -1.0, y: -1.0 },
            max: Vec2 { x: 1.0, y: 1.0 },
            obstacles: vec![
                Obstacle::Box {
                    cx: 0.5,
                    cy: 0.0,
                    hx: 0.1,
                    hy: 0.2,
                },
                Obstacle::Circle {
                    cx: -0.5,
                    cy: 0.5,
                    r: 0.1,
                },
            ],
        }
    }

    #[test]
    fn discs_against_boxes_circles_and_bounds() {
        let w = world();
        assert!(!w.collides(0.0, 0.0, 0.05));
        // Box edge at x = 0.4: a disc of 0.05 at 0.36 misses, at 0.36 with 0.05 + ... hits.
        assert!(!w.collides(0.34, 0.0, 0.05));
        assert!(w.collides(0.36, 0.0, 0.05));
        // Near the box corner (0.4, 0.2): distance from (0.37, 0.23) is 0.0424.
        assert!(w.collides(0.37, 0.23, 0.05));
        assert!(!w.collides(0.36, 0.24, 0.05));
        // Circle: centre distance 0.14 < 0.1 + 0.05.
        assert!(w.collides(-0.5, 0.36, 0.05));
        assert!(!w.collides(-0.5, 0.34, 0.05));
        // Bounds.
        assert!(w.out_of_bounds(0.97, 0.0, 0.05));
        assert!(!w.out_of_bounds(0.95, 0.0, 0.05));
        assert!(w.out_of_bounds(0.0, -1.2, 0.05));
        assert!(w.out_of_bounds(f64::NAN, 0.0, 0.05));
        assert_eq!(w.obstacles[0].distance(0.5, 0.0), 0.0);
    }
}
