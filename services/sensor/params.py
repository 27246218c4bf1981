"""Every gain and time constant of the simulated BioTac, named once with its source.

Sources: SynTouch BioTac manual figures quoted in docs/design.md §6 ("manual");
Hertz/Cattaneo-Mindlin contact mechanics (docs/design.md §6); the real recordings in
../shared/data/real ("Penn" = the Penn haptics HDF5 files, "slide" = the biotac-slide CSVs;
numbers measured with numpy, see the sensor report). "Tuned" marks a value chosen so that
simulated statistics match those ranges.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

from slipguard.constants import PDC_FLUID_TAU_S, PDC_PA_PER_COUNT, PENN_LOAD_PDC
from slipguard.skin_mechanics import DEFAULT_PDC_LAW, PDC_LAWS

PAC_PA_PER_COUNT = 0.37  # manual: Pac 0.37 Pa/bit
# Pac's gain on the fluid pressure, calibrated on the Penn presses: with the manual's ratio
# (36.5 / 0.37 = 98.6 Pac counts per Pdc count) the simulated presses answer a Pdc ramp with
# -1.495 Pac counts per count/s (realism's pac_press_ramp_gain, 12 trials at 150 counts),
# the 59 Penn squeezes' presses with -1.068 (median; -1.157..-0.677): the ratio scales the
# gain. A ramp measures only gain x high-pass time constant; the 10 Hz corner stays the
# manual's, since it also shapes the rest vibration and the 30-200 Hz band of §2.4.
PAC_RAMP_CALIBRATION = 1.068 / 1.495

# Mean no-contact electrode levels of the two Penn sensors (cork_pdc100_1cm_01, frames 0-500,
# average of finger_0 and finger_1), E1..E19. Each simulated sensor scatters around these.
PENN_ELECTRODE_REST = (
    3220.0, 3668.0, 3670.0, 3554.0, 3655.0, 3476.0, 3308.0, 3419.0, 3412.0, 3502.0,
    3130.0, 3642.0, 3666.0, 3518.0, 3644.0, 3518.0, 3618.0, 3673.0, 3596.0,
)  # fmt: skip


@dataclass(frozen=True)
class BioTacParams:
    """The BioTac signal model's parameters (docs/design.md §6); defaults give the real ranges."""

    def __post_init__(self) -> None:
        if self.pdc_law not in PDC_LAWS:
            raise ValueError(f"unknown pdc_law {self.pdc_law!r}; known: {', '.join(PDC_LAWS)}")

    # --- contact mechanics -----------------------------------------------------------------
    # Hertz footprint and Cattaneo-Mindlin shear: slipguard.skin_mechanics (shared with the arm)
    force_eps_n: float = 1e-4  # below this normal force the skin is not in contact (numerical)

    # --- Pdc: fluid pressure (manual: 0.0365 kPa/bit, saturates near 2 N) -------------------
    # P = F / A_eff while the fluid carries the load: 170 counts/N * 36.5 Pa = 6.2 kPa/N, i.e.
    # A_eff ~ 160 mm^2 of fluid-backed skin; tanh saturation as the skin reaches the core.
    # On the tanh map the paper's targets 20/50/80 counts lie at 0.12/0.30/0.49 N, +290 at 2 N (Penn
    # squeezes: +100..+335).
    pdc_gain_counts_per_n: float = 170.0
    pdc_sat_counts: float = 450.0  # tanh ceiling of tared Pdc (tuned: Penn max ~ +470)
    # pdc_law "biotac-fem" (physics.pdc_law, the default) replaces that map by the FE model's
    # fluid pressure over force (skin_mechanics.BIOTAC_FEM_FLUID_PA, 82-112 counts/N over
    # 0-1.5 N), continued past the source's 1.54 N at its last slope, without a ceiling below
    # the ADC's; the sensor's gain spread scales it too. The sources disagree: the manual has
    # Pdc saturating near 2 N (the tanh knee), the FE model shows no saturation up to its
    # 1.54 N, and the Penn squeezes reach +526 (median squeeze maximum +384), above the tanh
    # ceiling. Real recordings outweigh a tuned ceiling: the FE map is the rig, "tanh" the rig
    # of the stores made before it.
    pdc_law: str = DEFAULT_PDC_LAW
    pdc_pa_per_count: float = PDC_PA_PER_COUNT
    pdc_gain_spread: float = 0.08  # relative std of the gain between sensors (tuned)
    fluid_tau_s: float = PDC_FLUID_TAU_S  # first-order fluid lag
    pdc_rest_range: tuple[float, float] = (776.0, 864.0)  # Penn rest levels, per sensor
    pdc_noise_counts: float = 0.3  # Penn rest std 0.0-0.6 counts (before rounding)

    # --- Pac: AC-coupled dynamic pressure (manual: 0.37 Pa/bit, band ~10-1040 Hz) -----------
    # Pac counts per Pdc count of fluid pressure (70.5); Pac falls while Pdc rises: a ramp's
    # Pac offset is -70.5 * 15.9 ms = -1.12 s * dPdc/dt (the Penn presses: -1.07, above).
    pac_per_pdc: float = PDC_PA_PER_COUNT / PAC_PA_PER_COUNT * PAC_RAMP_CALIBRATION
    pac_sign: float = -1.0
    pac_band_hz: tuple[float, float] = (10.0, 1040.0)  # manual, first-order edges
    pac_centre_range: tuple[float, float] = (2028.0, 2058.0)  # Penn rest means, per sensor
    pac_white_counts: float = 1.0  # Penn PSD floor above 300 Hz ~ 1e-3 counts^2/Hz
    pac_coloured_counts: float = 4.0  # Penn rest: 10-150 Hz band, long-window std ~5 (tuned)
    pac_coloured_hz: float = 100.0  # 2nd-order low-pass of that rest vibration (Penn PSD)
    pac_noise_spread: float = 0.12  # relative std of noise levels between sensors (tuned)

    # Skin/fluid resonance that rings after impacts and carries rubbing noise (tuned so that
    # the energy sits in the 30-200 Hz band the spectral detector of paper §2.4 watches).
    skin_res_hz: float = 110.0
    skin_res_q: float = 1.2
    impact_gain_counts_per_n: float = 3000.0  # per N of normal-force change in one substep
    slip_onset_gain: float = 4000.0  # counts per (m/s of slip-speed increase * N of Fn)

    # Texture vibration while sliding, f = speed / wavelength (docs/design.md §6)
    texture_gain_counts: float = 9.0  # amplitude at 1 N, 20 mm/s, roughness 1 (tuned)
    texture_force_exp: float = 0.7  # amplitude ~ Fn^0.7: contact area and load (tuned)
    texture_speed_ref: float = 0.02  # m/s (slide recordings move at ~0.02 m/s)
    texture_speed_exp: float = 0.5  # texture and rubbing amplitude ~ speed^0.5 (tuned)
    texture_h2: float = 0.35  # second-harmonic share (non-sinusoidal ridges)
    texture_phase_jitter: float = 0.15  # rad per sample random walk (irregular texture)
    texture_speed_onset: float = 1e-3  # m/s: texture and rubbing ramp in over this speed

    # Rubbing and stick-slip while sliding (broadband into the skin resonance). A real slide
    # is no louder than its own rest at 100-300 Hz (Penn, 1 cm/s at ~150 counts: slide / rest
    # 0.87 [0.65, 1.22] over 60 fingers). The two gains (tuned at 8 and 120: 4.3 counts at
    # 100-300 Hz on the Penn-like slides against Penn's 1.43 [1.11, 1.88]) are scaled together
    # by 0.29, so that what they add there over the slide without them (1.3 counts in
    # quadrature, replays of the six Penn-like slides) is what the loudest Penn finger has
    # above its rest: sqrt(1.22^2 - 1) x its 1.85-count floor.
    rub_gain_counts: float = 2.3  # white excitation at 1 N, 20 mm/s, roughness 1 (fitted)
    rub_smooth_floor: float = 0.25  # a glass-smooth surface still rubs (rubber friction)
    stickslip_gain_counts: float = 35.0  # per N of mu*Fn per release event (fitted)
    stickslip_length_m: float = 2e-3  # mean sliding distance between stick-slip events

    # The arm-object system's normal-pressure fluctuation while the contact slides: the real
    # slide's 10-100 Hz. Over the Penn slides' middle half it reads 4.3 / 5.6 counts RMS at
    # 10-30 / 30-100 Hz and falls by -49 dB/decade from 30 to 100 Hz; it follows Pdc (coherence
    # 0.88 at 2-10 Hz, 0.67 at 10-20 Hz), is anti-phase between the gripper's two fingers (they
    # and the object moving against each other) and grows as Pdc^0.65-1.04 on the metal bar.
    # pybullet's rigid arm and object make none of it, so the sensor adds it to the pressure
    # Pac reads: white noise through a low-pass, its level following tared Pdc while the skin
    # slides. Corner and level fitted to both bands on replays of the Penn-like slides
    # (config.files.REALISM_COLLECTS). Not modelled: its Pdc part (~0.06 counts, below Pdc's
    # quantum), the two fingers' anti-phase (each simulated finger draws its own), any speed
    # law beyond the onset ramp of texture_speed_onset (Penn slides at 1 cm/s only).
    slide_wobble_counts: float = 8.0  # RMS before the 10 Hz AC coupling, at the ref (fitted)
    slide_wobble_hz: float = 44.0  # corner of the low-pass (fitted, above)
    slide_wobble_order: int = 4  # Butterworth order: -80 dB/decade (Penn: -49, 30-100 Hz)
    slide_wobble_pdc_ref: float = PENN_LOAD_PDC  # tared Pdc counts: the Penn load
    slide_wobble_pdc_exp: float = 0.7  # level ~ Pdc^0.7 (Penn's metal bar, above)

    # Incipient slip (Cattaneo-Mindlin annulus) micro-vibration before gross slip
    # Only while the tangential load changes: under a steady load the Cattaneo-Mindlin annulus
    # stands still, and the Penn holds' Pac frame std (2.73 [2.25, 3.51] counts) is their rest's
    # (2.54 [2.01, 3.15]). A steady share of 0.25 (tuned, before) gave the simulated hold 5.2.
    micro_gain_counts: float = 14.0  # white excitation at annulus 1, 1 N (tuned)
    micro_rate_ref_n_per_s: float = 2.0  # frame-mean dFt/dt at which the rate term equals 1
    micro_rate_cap: float = 2.5  # the rate term saturates (the annulus cannot slip faster)

    # Motor/gearbox vibration transmitted through the arm (paper §4.1: breaks spectral slip)
    motor_gain_counts: float = 9.0  # fundamental amplitude at full speed (tuned)
    motor_speed_ref: float = 0.1  # rad/s, joint-speed norm at which amplitude is 63 %
    motor_f0_hz: float = 60.0  # fundamental at the lowest speed
    motor_hz_per_rad_s: float = 300.0  # fundamental rises with joint speed ...
    motor_f_max_hz: float = 110.0  # ... up to here; harmonics reach ~330 Hz
    motor_harmonics: tuple[float, ...] = (1.0, 0.55, 0.3)

    # --- electrodes: E = 4095 / (1 + Z / 10 kOhm) (manual) ---------------------------------
    electrode_rest: tuple[float, ...] = PENN_ELECTRODE_REST
    electrode_rest_spread: float = 25.0  # counts, std between sensors (Penn finger_0 vs _1)
    electrode_gap_m: float = 2.0e-3  # skin-to-core fluid layer (7 mm skin, ~5 mm electrodes)
    # The Penn squeeze-and-hold's per-electrode pattern (median over 60 fingers, hold's second
    # half): the tip facet's 7-10 fall ~30 counts, the finger's sides (1, 4, 6, 11, 14, 16:
    # electrode normals along +-y) rise 30-69, the pad's diagonals (2, 3, 5, 12, 13, 15) and
    # 17-19 only -10..+16. Fitted to it (Nelder-Mead), replaying the contacts of the simulated
    # Penn collection's holds (straight descent, §3.2) through the sensor: the compression
    # spread through the 2 mm skin-to-core layer and a bulge growing toward the sides (below):
    # 7.6 counts RMS over the 19 electrodes (the previous fit, made on holds whose descent
    # steered along the estimate: 15.1 on these; before it 21.9).
    electrode_kernel_m: float = 2.0e-3  # spread of skin compression (the layer, above)
    # gap closure per metre of Hertz indentation a^2/R, fitted with the pattern above at the
    # Penn squeezes' own load (150 counts)
    compress_gain: float = 0.81
    # Shear: "tangential forces result in sliding of the skin, causing a distributed pattern of
    # impedance changes in electrodes along the sides of the finger" (SynTouch, Force Sensing;
    # Lin et al., ICRA 2013). The Penn slides (lateral, along the sensor's y) show it: slide
    # minus hold, the side electrodes 11 and 1 move -258 / +128 counts (median of the 60
    # fingers, the two fingers mirrored), 14 / 4 -77 / +44, 16 / 6 -50 / +35, the facet and the
    # pad < 40. Two terms, the local one under the contact and the skin dragged over the core:
    # closure (shift . n_i) exp(-|r_i| / drag_length), n_i the electrode's normal, r_i its
    # distance from the contact. Fitted together, replaying the simulated Penn collection's
    # slides turned to slide along y (the arm's shear ~0.23 mm there), with the drag's creep
    # (below): 17 counts RMS over the 19 electrodes against that pattern (the local dipole
    # alone, tuned 3.5: 78). The gain also holds what the arm's shear lacks: the real skin
    # slides over the core further than the contact's stick travel (Penn's forces are unknown,
    # so the two cannot be told apart).
    dipole_gain: float = 1.0  # leading-side closure / trailing-side opening per shift (fitted)
    dipole_kernel_m: float = 4.5e-3
    drag_gain: float = 3.1  # gap closure per metre of shift along the electrode normal (fitted)
    drag_length_m: float = 9.5e-3  # its decay with distance from the contact (fitted)
    # The drag grows with the load faster than the contact's shear (its stick travel, ~Fn^(2/3))
    # below the Penn load: slid laterally, the slide CSVs' side electrodes 1 and 11 move 26-28
    # counts at ~30 tared Pdc counts (median over the 30 slides), the Penn fingers' ~200 at
    # ~150. So the drag is scaled by min(Pdc / drag_pdc_ref, 1)^drag_pdc_exp, the exponent
    # fitted on replays of CSV-like collections (their load and speed) to the CSVs' 27 counts:
    # exponent 0.25 reads 30, 0.5 reads 20, no law 47 (the note on issue 12). The training
    # targets (20-80 counts) lie between the two sources. Above the Penn load the drag follows
    # the shear alone (~Fn^(2/3)), which grows faster than Penn's own fingers do (60-227
    # counts: as Pdc^0.30, r 0.65, the creep mixed in): the model may out-grow Penn there.
    drag_pdc_ref: float = PENN_LOAD_PDC  # tared Pdc counts: the Penn load
    drag_pdc_exp: float = 0.3  # (fitted)
    # The drag creeps while the skin slides: through every Penn slide (60 of 60 fingers, 1 cm/s
    # at ~142 counts) the side electrodes' drag jumps at the onset (~100 counts in 0.1-0.6 s)
    # and then grows on, linearly (46 counts/s over 0.7-2.3 s, 44 over 2.4-4 s; median over
    # fingers), by 0.45 of the onset's jump per second (median; r 0.59 between the two). A
    # viscoelastic skin over its fluid: a first-order lag of the elastic drag added at
    # drag_creep_per_s x its time constant, so it grows by drag_creep_per_s of the elastic drag
    # per second at first, at the texture's speed ramp (0.91 at 1 cm/s: 0.5 x 0.91 = 0.45). No
    # curvature within the 4 s slides, so the time constant is only bounded (>> 4 s; taken 20
    # s: beyond 4 s of sliding the growth is its extrapolation). A stuck skin (a hold under a
    # steady shear) keeps what it crept and creeps no further, for want of a source; growth
    # with the time under load rather than the sliding is not told apart (the slide CSVs,
    # already sliding at 2-3 cm/s when they start, follow their falling Pdc).
    drag_creep_per_s: float = 0.5  # growth per second relative to the elastic drag (fitted)
    drag_creep_tau_s: float = 20.0  # the creep's time constant (bounded only: >> 4 s)
    # The skin bulges outward with fluid pressure where nothing holds it: at an electrode with
    # normal n, by balloon_floor + (1 - balloon_floor) |n_y|^balloon_side_exp of the sides'
    # bulge (the pad and the tip facet lie on the contact and the core). Fitted (above).
    balloon_m_per_count: float = 1.07e-6  # a side electrode's bulge per Pdc count (fitted)
    balloon_side_exp: float = 2.95  # (fitted)
    balloon_floor: float = 0.03  # share at the pad and the facet, n_y = 0 (fitted)
    balloon_spread: float = 0.15  # each electrode's bulge: relative std between sensors (~15%)
    electrode_noise_counts: float = 0.4  # Penn rest std 0.1-0.9

    # --- temperature: the heated fluid cooling in contact ------------------------------------
    tdc_rest_mean: float = 1935.0  # Penn rest levels 1862-2098; README "~1930-1940"
    tdc_rest_spread: float = 20.0
    tdc_counts_per_k: float = 40.0  # thermistor scale (assumed; sets the drop per kelvin)
    fluid_over_ambient_k: float = 8.0  # heater set point above ambient (assumed)
    heater_tau_s: float = 10.0  # recovery after release (Penn: ~7 counts in ~10 s)
    # Fitted to the Penn squeezes' median Tdc over their first 12 s (1.4 N, cork e ~120 and a
    # metal bar e ~13,000; tests/sensor/test_thermal.py checks the fit): flat for ~1 s, then -1..-2
    # counts/s to about -10 at 12 s on both. The two objects are alike to 1 count, so the
    # early cooling is the cold skin pressed onto the heated core (SynTouch's thermal notes:
    # similar for all materials at first), not heat into the object: the knee sits below
    # every object's effusivity (share ~1) and the surface barely warms. 0.46 counts RMS;
    # with a knee of 150 (the object's share mattering) the best fit is 2.1 counts RMS.
    contact_cool_per_s: float = 0.0041  # fluid cooling rate at 1 N (fitted, above)
    thermal_knee_effusivity: float = 1.0  # skin resistance as an effusivity (fitted, above)
    surface_tau_s: float = 36.0  # object surface warm-up at e = knee, x sqrt(e / knee) (fitted)
    thermistor_lag_s: float = 1.04  # the core's thermistor behind the fluid (fitted, above)
    surface_release_tau_s: float = 0.5  # a released surface patch is forgotten
    # Tac fitted to the same squeezes' median Tac (rises to ~40 counts at 3 s and decays): 5.2
    # counts RMS over 12 s; the cork's decays faster than the metal's after 6 s, which the
    # object-independent cooling above cannot show. Before (25, 2.0 s): 13.6 counts RMS.
    tac_gain: float = 43.5  # Tac counts per high-passed Tdc count (fitted, above)
    tac_tau_s: float = 0.68  # Tac AC coupling (fitted, above)
    tac_centre_range: tuple[float, float] = (2030.0, 2058.0)  # Penn rest means
    tac_noise_counts: float = 1.0
    ambient_walk_k: float = 2e-4  # per-frame random walk of ambient (Tdc toggles, Tac wander)
    tdc_noise_counts: float = 0.3


def sensor_digest(params: BioTacParams | None = None) -> str:
    """A name for a parameter set of the simulated BioTac (its Pdc map aside, which the rig
    names itself): the first 12 hex digits of the SHA-256 of its fields as sorted JSON. The
    defaults' digest is constants.SENSOR_MODEL, which stores record with their rig."""
    fields = dataclasses.asdict(params or BioTacParams())
    fields.pop("pdc_law")
    text = json.dumps(fields, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:12]
