# Cupstock paperboard (DESIGN §6: 0.28-0.45 mm board, rho ~600 kg/m3, yield 15-34 MPa).
name: paperboard
density_kg_m3: 600.0
strength_pa: 25.0e6        # bending yield strength (mid of 15-34 MPa)
youngs_modulus_pa: 4.0e9
poisson_ratio: 0.3
brittle: false
safety_factor: 1.0         # applied to strength for brittle materials only
k_m: 1.0                   # paper's material coefficient k_m (1 = the plate model as is)
friction_static: 0.35      # skin on paper 0.27-0.42
friction_dynamic: 0.30
restitution: 0.1
