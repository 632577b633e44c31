# Polypropylene (DESIGN §6: rho ~905, yield 31-37 MPa).
name: pp
density_kg_m3: 905.0
strength_pa: 34.0e6
youngs_modulus_pa: 1.5e9
poisson_ratio: 0.42
brittle: false
safety_factor: 1.0
k_m: 1.0
friction_static: 0.3
friction_dynamic: 0.25
restitution: 0.2
