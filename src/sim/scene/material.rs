//! Surface materials and map classes of the scene.

/// Surface material; decides reflectivity and the truth class of ground hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Material {
    Asphalt = 0,
    Paint = 1,
    Concrete = 2,
    Grass = 3,
    Wall = 4,
    Glass = 5,
    VehiclePaint = 6,
    Metal = 7,
    Bark = 8,
    Foliage = 9,
    Person = 10,
}

impl Material {
    pub(super) fn from_u8(v: u8) -> Material {
        match v {
            0 => Material::Asphalt,
            1 => Material::Paint,
            2 => Material::Concrete,
            _ => Material::Grass,
        }
    }
    /// Base reflectivity on the VLP-32C's 0–255 scale at normal incidence.
    pub fn reflectivity(self) -> f64 {
        match self {
            Material::Asphalt => 12.0,
            Material::Paint => 85.0,
            Material::Concrete => 35.0,
            Material::Grass => 22.0,
            Material::Wall => 45.0,
            Material::Glass => 0.0,
            Material::VehiclePaint => 60.0,
            Material::Metal => 90.0,
            Material::Bark => 25.0,
            Material::Foliage => 18.0,
            Material::Person => 30.0,
        }
    }
}

/// Truth class of a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Class {
    Road = 0,
    OtherGround = 1,
    Obstacle = 2,
}
