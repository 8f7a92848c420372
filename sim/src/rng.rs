//! SplitMix64, the random stream of odometry and sensor noise: seeded per robot, so
//! runs repeat bit for bit on any thread count.

use std::f64::consts::TAU;

/// SplitMix64: a small, fast, well-mixed stream; one per robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rng(pub(crate) u64);

impl Rng {
    pub(crate) fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1].
    pub(crate) fn uniform(&mut self) -> f64 {
        ((self.next() >> 11) + 1) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Standard normal (Box–Muller).
    pub(crate) fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (TAU * u2).cos()
    }

    /// A standard normal by Marsaglia and Tsang's ziggurat (128 layers): one draw, a
    /// table lookup and a multiply for about 98.8 % of normals, no logarithm. The layer
    /// comes from the draw's low 7 bits, the signed value from its high 32.
    pub(crate) fn normal_zig(&mut self) -> f64 {
        let z = ziggurat();
        loop {
            let u = self.next();
            let i = (u & 127) as usize;
            let h = (u >> 32) as u32 as i32;
            let x = f64::from(h) * z.w[i];
            if u64::from(h.unsigned_abs()) < z.k[i] {
                return x;
            }
            if i == 0 {
                // The tail beyond r: Marsaglia's exponential method.
                let r = ZIG_R;
                loop {
                    let x = -self.uniform().ln() / r;
                    let y = -self.uniform().ln();
                    if y + y >= x * x {
                        return if h > 0 { r + x } else { -r - x };
                    }
                }
            }
            // The wedge between layers i − 1 and i.
            if z.f[i] + self.uniform() * (z.f[i - 1] - z.f[i]) < (-0.5 * x * x).exp() {
                return x;
            }
        }
    }
}

/// Where the ziggurat's base layer meets its tail, and the area of each layer.
const ZIG_R: f64 = 3.442_619_855_899;
const ZIG_V: f64 = 9.912_563_035_262_17e-3;

/// The ziggurat's tables (Marsaglia and Tsang 2000, 128 layers, 32-bit values).
struct Ziggurat {
    /// Layer i accepts |h| below k[i] at once.
    k: [u64; 128],
    /// A draw's value per unit of h.
    w: [f64; 128],
    /// The density at each layer's edge.
    f: [f64; 128],
}

fn ziggurat() -> &'static Ziggurat {
    static TABLES: std::sync::OnceLock<Ziggurat> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let m = 2f64.powi(31);
        let mut z = Ziggurat {
            k: [0; 128],
            w: [0.0; 128],
            f: [0.0; 128],
        };
        let (mut d, mut t) = (ZIG_R, ZIG_R);
        let q = ZIG_V / (-0.5 * d * d).exp();
        z.k[0] = ((d / q) * m) as u64;
        z.k[1] = 0;
        z.w[0] = q / m;
        z.w[127] = d / m;
        z.f[0] = 1.0;
        z.f[127] = (-0.5 * d * d).exp();
        for i in (1..=126).rev() {
            d = (-2.0 * (ZIG_V / d + (-0.5 * d * d).exp()).ln()).sqrt();
            z.k[i + 1] = ((d / t) * m) as u64;
            t = d;
            z.f[i] = (-0.5 * d * d).exp();
            z.w[i] = d / m;
        }
        z
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ziggurat_normals_have_the_normal_moments_and_tails() {
        let mut rng = Rng(11);
        let n = 2_000_000;
        let (mut sum, mut sq, mut quad, mut beyond2, mut beyond35) = (0.0, 0.0, 0.0, 0, 0);
        for _ in 0..n {
            let x = rng.normal_zig();
            sum += x;
            sq += x * x;
            quad += x * x * x * x;
            beyond2 += usize::from(x.abs() > 2.0);
            beyond35 += usize::from(x.abs() > ZIG_R);
        }
        let nf = n as f64;
        let (mean, var) = (sum / nf, sq / nf - (sum / nf).powi(2));
        // Standard errors: 1/√n for the mean, √(2/n) for the variance; 5 of each.
        assert!(mean.abs() < 5.0 / nf.sqrt(), "mean {mean}");
        assert!(
            (var - 1.0).abs() < 5.0 * (2.0 / nf).sqrt(),
            "variance {var}"
        );
        assert!(
            (quad / nf - 3.0).abs() < 0.05,
            "fourth moment {}",
            quad / nf
        );
        // P(|x| > 2) = 0.045500, P(|x| > r) = 5.76e-4: the tail is drawn too.
        let p2 = beyond2 as f64 / nf;
        assert!(
            (p2 - 0.0455).abs() < 5.0 * (0.0455 * 0.9545 / nf).sqrt(),
            "P(|x|>2) {p2}"
        );
        let pr = beyond35 as f64 / nf;
        assert!(
            (pr - 5.76e-4).abs() < 5.0 * (5.76e-4 / nf).sqrt(),
            "P(|x|>r) {pr}"
        );
    }
}
