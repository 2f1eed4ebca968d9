use super::*;

#[test]
fn flat_ground_hit_is_exact() {
    let s = Scene::new(Ground::flat(-50.0, -50.0, 0.2, 500, 500, 0.0), vec![]);
    let e = (-10f64).to_radians();
    let d = [e.cos() * 0.6, e.cos() * 0.8, e.sin()];
    let h = s.cast([0.0, 0.0, 2.0], d, 200.0, &[]).unwrap();
    assert!((h.t_m - 2.0 / (-e).sin()).abs() < 1e-9, "{}", h.t_m);
    assert_eq!(h.class, Class::Road);
}

#[test]
fn curb_step_is_a_vertical_wall() {
    let mut g = Ground::flat(0.0, -10.0, 0.2, 100, 100, 0.0);
    for iy in 0..100 {
        for ix in 50..100 {
            g.height_m[iy * 100 + ix] = 0.12;
            g.material[iy * 100 + ix] = Material::Concrete as u8;
        }
    }
    g.finish();
    let s = Scene::new(g, vec![]);
    // Nearly horizontal ray at z = 0.05 towards +x hits the wall at x = 10 m.
    let h = s
        .cast([1.0, 0.0, 0.05], [1.0, 0.0, 0.0], 100.0, &[])
        .unwrap();
    assert!((h.point[0] - 10.0).abs() < 1e-9, "{:?}", h.point);
    assert_eq!(h.normal, [-1.0, 0.0, 0.0]);
    assert_eq!(h.class, Class::OtherGround);
}

#[test]
fn box_and_cylinder_against_closed_form() {
    let g = Ground::flat(-50.0, -50.0, 0.5, 200, 200, -5.0);
    let b = Prim::boxed([20.0, 0.0], 0.3, 4.0, 2.0, -5.0, 3.0, Material::Wall);
    let c = Prim {
        shape: Shape::Cyl {
            c: [0.0, 15.0],
            r: 0.5,
        },
        z0_m: -5.0,
        z1_m: 3.0,
        material: Material::Metal,
        windows: false,
    };
    let s = Scene::new(g, vec![b, c]);
    let h = s
        .cast([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], 100.0, &[])
        .unwrap();
    assert!((h.t_m - 14.5).abs() < 1e-9);
    // Ray along the box's own axis through its centre: enters at 20 − 2 m.
    let d = [0.3f64.cos(), 0.3f64.sin(), 0.0];
    let o = [20.0 - 30.0 * d[0], -30.0 * d[1], 0.0];
    let h = s.cast(o, d, 100.0, &[]).unwrap();
    assert!((h.t_m - 28.0).abs() < 1e-9, "{}", h.t_m);
    assert_eq!(h.class, Class::Obstacle);
}
