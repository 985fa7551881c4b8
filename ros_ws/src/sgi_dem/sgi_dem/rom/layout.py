"""Index names of the ROM kernel's float64 vectors (the only place they are defined)."""

from __future__ import annotations

# params: resistance coefficients (docs/ROM.md) ...
P_K_DOWN = 0       # frictional stress on downward-facing elements / (rho_b g zeta)
P_K_SIDE = 1       # on sideways-facing elements
P_K_UP = 2         # on upward-facing elements (lifting the overburden)
P_INERTIAL = 3     # c_i: inertial stress / (rho_b v_n^2)
P_MU_T = 4         # tangential / normal stress on advancing elements
P_TAU_REST = 5     # tangential stress from the rest pressure / (rho_b g zeta)
P_JANSSEN = 6      # saturation depth lambda of zeta (m)
P_BUBBLE_FACTOR = 7  # share of the cell thickness the bubble's stress acts on
# ... the bed ...
P_DENSITY = 8      # bulk density rho_b (kg/m^3)
P_GRAVITY = 9      # g (m/s^2)
P_THICKNESS = 10   # cell thickness (m)
# ... the intruder and its bladder ...
P_RADIUS = 11      # m
P_MASS = 12        # kg
P_INERTIA = 13     # about the centre of mass, kg m^2
P_OFFSET_X = 14    # centre of mass from the disk centre, body frame (m)
P_OFFSET_Y = 15
P_BLADDER_ANGLE = 16  # body frame, from +x, CCW (rad)
P_R_INITIAL = 17   # m
P_R_MAX = 18       # m
P_VOLUME_RATE = 19  # m^3/s at duty 1
# ... and the discretisation.
P_V_REG = 20       # regularisation speed of the direction of motion (m/s)
P_N_RIM = 21       # rim elements
P_N_BUBBLE = 22    # bubble elements
P_PLATE_DRAG = 23  # mobilised plate friction: sigma_f x (1 + plate_drag z / lambda_p)
P_PLATE_LENGTH = 24  # lambda_p = t / (2 c_plate), the cell's Janssen length (m; 0: none)
P_SIZE = 25

# state: the disk centre in the cell frame (free surface y = 0) ...
S_X = 0            # m
S_Y = 1            # m
S_THETA = 2        # rad, CCW +
S_VX = 3           # m/s
S_VY = 4           # m/s
S_OMEGA = 5        # rad/s
S_VOLUME = 6       # bladder volume (m^3)
S_INFLATED = 7     # 1 once the pump has run (the film is flush with the rim before)
S_T = 8            # s since the release
# ... and the resistance applied over the last step.
S_FX = 9           # N
S_FY = 10          # N
S_TORQUE = 11      # about the disk centre, N m
S_TORQUE_BUBBLE = 12  # the bubble's share, N m
S_Y_MIN = 13       # lowest y of the centre so far (m)
S_SIZE = 14

ST_OK = 0
ST_SINGULAR = 1    # the step's 3x3 system had no solution
ST_NONFINITE = 2   # a NaN or inf in the pose or velocity
ST_TRIGGER = 3     # the in-kernel threshold rule fired (not an error)
STATUS_TEXT = {ST_OK: 'ok', ST_SINGULAR: 'singular step matrix',
               ST_NONFINITE: 'non-finite pose or velocity', ST_TRIGGER: 'threshold reached'}
