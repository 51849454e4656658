//! [`generate`]: one seeded ChaCha8 stream per family and seed drives the layout, the
//! walls, the furniture and the paintings, in that order.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::apartment::apartment_layout;
use super::office::office_layout;
use super::split::{SceneFamily, Split};
use super::styles::Style;
use crate::error::Result;
use crate::scene::Scene;

/// Generates the scene of `family` for `seed`.
pub fn generate(family: SceneFamily, seed: u64) -> Result<Scene> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ family.stream().rotate_left(32));
    let split = Split::of_seed(seed).map(|s| s.name()).unwrap_or("extra");
    let name = format!("{}-{split}-{seed}", family.name());
    let style = Style::of(family);
    let mut builder = match family {
        SceneFamily::Apartment => apartment_layout(style, &mut rng),
        SceneFamily::Office => office_layout(style, &mut rng),
    };
    builder.build_walls();
    builder.furnish(style, &mut rng);
    builder.hang_paintings(&mut rng);
    let scene = builder.finish(name, family, seed);
    scene.validate()?;
    Ok(scene)
}
