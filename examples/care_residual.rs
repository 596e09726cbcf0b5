//! Print the relative CARE residual of the LQR gain and the gain's largest entries.
fn main() {
    let c = slung::config::Config::default();
    let l =
        slung::mpc::Lqr::new(&c.model, &c.limits, &c.controller.q_x, &c.controller.q_u).unwrap();
    println!("relative CARE residual {:.3e}", l.residual);
}
