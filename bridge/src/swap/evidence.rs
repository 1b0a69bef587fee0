//! When a SoC rise on the pad is a battery swap: only when the UAV sits
//! disarmed on the ground within [`ON_PAD_RADIUS_M`] of the pad, its SoC
//! rose by [`SOC_JUMP`] since it landed, and the station's own slot
//! reports show a pack taken from it since the landing began (a slot
//! whose charge fell by the same jump from its highest since then, or
//! that emptied). A spoofed SoC alone (a drop at landing, a rise later)
//! moves nothing: the bridge restarting a mission on the old pack is what
//! it would cost. `bridge.plausibility.swap_needs_station = false` drops
//! the station's part (stations that cannot show it); a swap resumed in
//! `Swapping` after a restart has no record of the slots at landing and
//! goes by the vehicle alone.

use droneport_model::geo::EnuFrame;
use shared_types::ipc::StationState;

use super::{LANDED_ON_GROUND, SOC_JUMP, VehicleView};

/// Horizontal distance from the pad within which the UAV is on it (the
/// station swaps within 3 m).
pub const ON_PAD_RADIUS_M: f64 = 3.0;

type Slots = [u8; StationState::MAX_SLOTS];

/// The station's side of one swap's evidence.
#[derive(Debug, Clone, PartialEq)]
pub struct SwapEvidence {
    /// `bridge.plausibility.swap_needs_station`.
    required: bool,
    /// The slots as the bridge believes them now (`None`: not heard).
    now: Option<Slots>,
    /// Each slot's highest charge since the landing began (`None`: not
    /// begun, or the station not heard since).
    peaks: Option<Slots>,
    /// A pack was seen taken since the landing began.
    taken: bool,
    /// Resumed after a restart in Swapping: no slots of the landing.
    resumed: bool,
    /// "SoC rose, no station evidence yet" was said.
    said: bool,
}

impl SwapEvidence {
    /// Evidence for one swap; `required`: the station must show it.
    pub fn new(required: bool) -> Self {
        SwapEvidence {
            required,
            now: None,
            peaks: None,
            taken: false,
            resumed: false,
            said: false,
        }
    }

    /// A swap resumed in Swapping after a restart: judged by the vehicle.
    pub fn resumed(mut self) -> Self {
        self.resumed = true;
        self
    }

    /// Whether the station's part is required.
    pub fn set_required(&mut self, required: bool) {
        self.required = required;
    }

    /// The landing begins: the slots now are what a pack is taken from.
    pub fn begin(&mut self) {
        self.peaks = self.now;
        self.taken = false;
    }

    /// The station's slots as believed now (set before every feed);
    /// `watching`: the landing has begun and the swap is not yet seen.
    pub fn observe(&mut self, slots: Option<Slots>, watching: bool) {
        self.now = slots;
        let Some(now) = slots.filter(|_| watching) else {
            return;
        };
        let Some(peaks) = &mut self.peaks else {
            // Not heard at the landing: from the first report since.
            self.peaks = Some(now);
            return;
        };
        let empty = StationState::EMPTY_SLOT;
        let jump = (SOC_JUMP * 100.0).round() as u8;
        for (peak, &c) in peaks.iter_mut().zip(&now) {
            if *peak != empty && (c == empty || c.saturating_add(jump) <= *peak) {
                self.taken = true;
            }
            if c != empty && (*peak == empty || c > *peak) {
                *peak = c;
            }
        }
    }

    /// Whether the station's reports showed a pack taken since the
    /// landing began (then the pack handed over is already counted out).
    pub fn pack_taken(&self) -> bool {
        self.taken
    }

    /// Whether the vehicle's state and the station's reports together
    /// show the pack swapped; `soc_landed` is the SoC on landing (NaN:
    /// unknown), `pad` `[lat, lon, ..]`, `uav` for the log.
    pub fn is_swap(&mut self, view: &VehicleView, soc_landed: f32, pad: [f64; 3], uav: u8) -> bool {
        let rose =
            view.soc.is_finite() && (soc_landed.is_nan() || view.soc >= soc_landed + SOC_JUMP);
        if !rose {
            return false;
        }
        let frame = EnuFrame::new([pad[0], pad[1], 0.0]);
        let p = frame.to_local(view.lat_deg, view.lon_deg, 0.0);
        let on_pad = view.landed_state == LANDED_ON_GROUND
            && !view.armed
            && p.x.hypot(p.y) <= ON_PAD_RADIUS_M;
        let station = !self.required || self.resumed || self.taken;
        if on_pad && station {
            return true;
        }
        if !self.said {
            self.said = true;
            macro_rules! say {
                ($level:ident) => {
                    tracing::$level!(
                        uav,
                        soc = view.soc,
                        was = soc_landed,
                        on_pad,
                        armed = view.armed,
                        landed_state = view.landed_state,
                        station_shows_a_pack_taken = self.taken,
                        "SoC rose, but not yet a swap: needs the UAV disarmed on the pad and \
                         the station's slots showing a pack taken"
                    )
                };
            }
            if on_pad {
                // The vehicle's report often comes before the station's.
                say!(info);
            } else {
                say!(warn);
            }
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAD: [f64; 3] = [49.72, 13.37, 0.0];

    fn view(soc: f32, armed: bool, on_pad: bool) -> VehicleView {
        VehicleView {
            armed,
            landed_state: LANDED_ON_GROUND,
            custom_mode: 0,
            mission_seq: 3,
            lat_deg: if on_pad { PAD[0] } else { PAD[0] + 0.001 },
            lon_deg: PAD[1],
            alt_amsl_m: 350.0,
            soc,
            home_amsl_m: Some(350.0),
            home: None,
        }
    }

    fn slots(charges: &[u8]) -> Option<Slots> {
        let mut s = [StationState::EMPTY_SLOT; StationState::MAX_SLOTS];
        s[..charges.len()].copy_from_slice(charges);
        Some(s)
    }

    #[test]
    fn a_soc_rise_is_a_swap_only_with_the_station_showing_a_pack_taken() {
        let mut e = SwapEvidence::new(true);
        e.observe(slots(&[100, 97, 40]), false);
        e.begin();
        // Charging during the landing is no pack taken.
        e.observe(slots(&[100, 98, 45]), true);
        assert!(
            !e.is_swap(&view(0.90, false, true), 0.30, PAD, 1),
            "SoC alone"
        );
        // The station swaps: the fullest pack's slot now holds the old one.
        e.observe(slots(&[31, 98, 45]), true);
        assert!(e.is_swap(&view(0.90, false, true), 0.30, PAD, 1));
        // ... but never armed, off the pad, or without the SoC jump.
        assert!(!e.is_swap(&view(0.90, true, true), 0.30, PAD, 1));
        assert!(!e.is_swap(&view(0.90, false, false), 0.30, PAD, 1));
        assert!(!e.is_swap(&view(0.40, false, true), 0.30, PAD, 1));
    }

    #[test]
    fn an_emptied_slot_shows_a_pack_taken_and_a_station_not_heard_at_landing_counts_from_its_first_report()
     {
        let mut e = SwapEvidence::new(true);
        e.begin();
        e.observe(slots(&[100, 100]), true);
        e.observe(slots(&[100, StationState::EMPTY_SLOT]), true);
        assert!(e.is_swap(&view(1.0, false, true), 0.25, PAD, 1));
    }

    #[test]
    fn not_required_or_resumed_goes_by_the_vehicle_alone() {
        let mut e = SwapEvidence::new(false);
        e.begin();
        assert!(e.is_swap(&view(1.0, false, true), 0.25, PAD, 1));
        let mut e = SwapEvidence::new(true).resumed();
        assert!(e.is_swap(&view(1.0, false, true), 0.25, PAD, 1));
        assert!(!e.is_swap(&view(1.0, false, false), 0.25, PAD, 1));
    }
}
