"""Numbers from the paper, the BioTac and the PA-10, each named once.

Section and equation numbers refer to Veiga, Peters, Hermans, IEEE Trans. Haptics 2018;
docs/design.md §5-6 give the sources of the sensor and arm facts.
"""

import numpy as np

# --- Timing (paper §2.2, §3.1) -----------------------------------------------------------
FRAME_HZ = 100  # every BioTac channel, the predictor and the controller run at 100 Hz
FRAME_DT = 1.0 / FRAME_HZ
PAC_PER_FRAME = 22  # Pac is sampled at 2.2 kHz and delivered in batches of 22 per frame
PAC_HZ = FRAME_HZ * PAC_PER_FRAME
SUBSTEPS = PAC_PER_FRAME  # physics substeps per frame: one Pac sample per step (docs/design.md §5)
PHYSICS_DT = FRAME_DT / SUBSTEPS

# --- BioTac layout (eq. 2) -----------------------------------------------------------------
N_ELECTRODES = 19
FEATURE_SIZE = N_ELECTRODES + PAC_PER_FRAME + 3  # x_t = [E, Pac(22), Pdc, Tdc, Tac]: 44
ADC_MAX = 4095  # 12-bit raw counts
# Where each channel sits in x_t (eq. 2).
X_ELECTRODES = slice(0, N_ELECTRODES)
X_PAC = slice(N_ELECTRODES, N_ELECTRODES + PAC_PER_FRAME)
X_PDC = N_ELECTRODES + PAC_PER_FRAME
X_TDC, X_TAC = X_PDC + 1, X_PDC + 2
PDC_PA_PER_COUNT = 36.5  # BioTac manual: Pdc 0.0365 kPa/bit
PDC_FLUID_TAU_S = 0.030  # Pdc's first-order fluid lag, "tens of ms" (docs/design.md §6)

# Electrode positions (mm) and outward normals in the sensor frame: +x toward the tip, pad on
# -z (balakumar-s/biotac_force_net, TAMS Gazebo plugin; docs/design.md §6).
ELECTRODE_POSITIONS_MM = np.array(
    [
        [0.993, -4.855, -1.116],
        [-2.700, -3.513, -3.670],
        [-6.200, -3.513, -3.670],
        [-8.000, -4.956, -1.116],
        [-10.500, -3.513, -3.670],
        [-13.400, -4.956, -1.116],
        [4.763, 0.000, -2.330],
        [3.031, -1.950, -3.330],
        [3.031, 1.950, -3.330],
        [1.299, 0.000, -4.330],
        [0.993, 4.855, -1.116],
        [-2.700, 3.513, -3.670],
        [-6.200, 3.513, -3.670],
        [-8.000, 4.956, -1.116],
        [-10.500, 3.513, -3.670],
        [-13.400, 4.956, -1.116],
        [-2.800, 0.000, -5.080],
        [-9.800, 0.000, -5.080],
        [-13.600, 0.000, -5.080],
    ]
)
ELECTRODE_NORMALS = np.array(
    [
        [0.196, -0.956, -0.220],
        [0.000, -0.692, -0.722],
        [0.000, -0.692, -0.722],
        [0.000, -0.976, -0.220],
        [0.000, -0.692, -0.722],
        [0.000, -0.976, -0.220],
        [0.500, 0.000, -0.866],
        [0.500, 0.000, -0.866],
        [0.500, 0.000, -0.866],
        [0.500, 0.000, -0.866],
        [0.196, 0.956, -0.220],
        [0.000, 0.692, -0.722],
        [0.000, 0.692, -0.722],
        [0.000, 0.976, -0.220],
        [0.000, 0.692, -0.722],
        [0.000, 0.976, -0.220],
        [0.000, 0.000, -1.000],
        [0.000, 0.000, -1.000],
        [0.000, 0.000, -1.000],
    ]
)

# --- Fingertip geometry and skin (docs/design.md §5-6; Narang et al., NVlabs/biotac_sim) ---
TIP_RADIUS_M = 0.007
TIP_CYLINDER_M = 0.012  # cylindrical part of the capsule; tip cap centre at x = 0
# The Penn recordings' load (../shared/data/real/penn-haptics): tared Pdc counts of their
# squeezes (median contact Pdc 151; their slides' 142.5), where the sensor's slide terms were
# fitted and the realism collection for that source presses
PENN_LOAD_PDC = 150.0

# --- Learning problem (eq. 1, §3.3, §4.4) -------------------------------------------------
HORIZONS_FRAMES = (0, 5, 10, 15, 20)  # tau_f; 0 is detection
P_THRESH_COUNTS = 8.0  # contact threshold on tared Pdc (original code)
DQ_THRESH_M = 5e-5  # end-effector displacement per frame above which a contact frame is slip
# The arm never presses harder than this (N): about twice the heaviest object's hold force (the
# watering can, m g / (2 mu) = 4.9 N), so every object can be held with margin and none is
# crushed by a controller that keeps pressing. A force, not a Pdc count: the counts per newton
# are the sensor's (physics.pdc_law), and on the tanh map tared Pdc saturates (~450 counts at
# ~4 N) below the heavy objects' hold forces.
PRESS_LIMIT_N = 10.0
ISO_10218_REDUCED_SPEED_M_S = 0.25  # ISO 10218-1:2011 §5.6: collaborative reduced speed

# delta of eq. (11), m/s: chosen once by `slipguard experiment delta` (calibration trials over
# objects of different weight with a tau_f = 0 detector, §2.6); used for every feature and
# horizon of the campaigns. Run on 2026-12-17 (100 trials, marker to watering can, 0.005-0.06
# m/s): every candidate held 13/20, so the trials cannot choose and the earlier 0.02 stays
# (the plane exit is stopped by the first slip said; how hard the finger then presses does
# not change which objects stay).
STABILIZATION_DELTA_M_S = 0.02

# Collection (§3.2): frames the tared Pdc must stay in its target band before the survey starts
SETTLE_FRAMES = 15

# Sliding labels: the skin slides over the object faster than the paper's per-frame threshold
# read as a speed (5 mm/s). Measured on a quick collection, the simulated sliding speed is
# bimodal: frames of the slip procedure slide at cm/s, static ones under 1 mm/s, and a 1 mm/s
# threshold would move under 5% of the slip frames.
SLIP_SPEED_THRESH_M_S = DQ_THRESH_M / FRAME_DT
LABEL_NO_CONTACT, LABEL_STATIC, LABEL_SLIP = -1, 0, 1
LABEL_UNKNOWN = -2  # contact frames of recordings without kinematics (no slip label possible)

# --- Data collection (§3.2) ---------------------------------------------------------------
REST_FRAMES = 20  # frames with no contact averaged into the rest baseline (taring, eq. 2)
OBJECTS = ("ball", "box", "cup", "marker", "measuring_stick", "tape", "watering_can")
NOVEL_OBJECT = "plastic_cup"  # the human-robot trial's object, never used for training
TARGET_PDC = (20.0, 50.0, 80.0)  # tared Pdc targets of the surveying controller
TRIALS_PER_PRESSURE = 10  # per procedure and object
SURVEY_SPEED_MAX = 0.05  # m/s, never exceeded by v_des (eq. 10)
STATIC_HOLD_S = 1.0
# How long a slip trial's tangential motion lasts (§3.2 gives no duration: ours); the realism
# collections slide as long as their real sources do (config.files.REALISM_COLLECTS). Short,
# since in the paper "the surveying motions only represent a small part of each data collection
# trial" and a classifier calling nothing slip scores above 90% accuracy (§3.5): slip is under
# 10% of the paper's contact frames (0.8 s slides: 19-20% of the sim-to-real collections', 2x
# already; 5 cm slides, 1-5 s: 35-38%). Models trained on 5 cm slides learn the steady Penn
# slides but press later at the plane's exit (issue 12's note of 2026-12-25).
SURVEY_S = 0.8
SURVEY_S_MAX = 5.0  # s: the Penn slides' length (a longer slide lengthens the trial's cap)
TRAIN_TRIALS, TEST_TRIALS = 7, 3  # split per (object, pressure, procedure)

# --- The simulated arm ---------------------------------------------------------------------
# A position servo's first-order lag on every velocity command (services/arm/servo.py): a loop
# gain of 20 1/s, where the servo-drive manuals' ranges for geared robot arms overlap.
SERVO_POSITION_GAIN_PER_S = 20.0
SERVO_TIME_CONSTANT_S = 1.0 / SERVO_POSITION_GAIN_PER_S

# The simulated BioTac's parameter set (sensor.params.sensor_digest of BioTacParams' defaults).
# A store records it with its rig (messages.RigPhysics.sensor) and refuses to resume with
# another sensor, which would mix two sensors in one dataset or campaign. Change it with the
# parameters (tests/sensor/test_biotac.py fails until it matches) and whenever the sensor
# model's code changes what it outputs.
SENSOR_MODEL = "b28c823165eb"

# --- Stabilization trials (§3.6) ----------------------------------------------------------
EXIT_LATERAL_STD = 0.05  # m/s, mean 0
EXIT_NORMAL_MEAN, EXIT_NORMAL_STD = 0.05, 0.05  # m/s
NO_SLIP_END_S = 2.0
TRIAL_MAX_S = 10.0
