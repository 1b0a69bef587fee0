//! PX4's flight modes as HEARTBEAT `custom_mode` carries them
//! (`px4_custom_mode.h`): main mode in bits 16..24, sub mode in 24..32.

/// Main mode AUTO.
pub const MAIN_MODE_AUTO: u8 = 4;

/// The AUTO sub modes the bridge commands and the simulator flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoMode {
    /// AUTO.TAKEOFF.
    Takeoff = 2,
    /// AUTO.LOITER, "Hold": hover, or fly to a DO_REPOSITION target.
    Loiter = 3,
    /// AUTO.MISSION.
    Mission = 4,
    /// AUTO.RTL.
    Rtl = 5,
    /// AUTO.LAND.
    Land = 6,
}

impl AutoMode {
    /// The sub mode number.
    pub fn sub_mode(self) -> u8 {
        self as u8
    }

    /// HEARTBEAT `custom_mode` of this AUTO mode.
    ///
    /// ```
    /// use droneport_mav::px4::AutoMode;
    /// assert_eq!(AutoMode::Mission.custom_mode(), 0x0404_0000);
    /// assert_eq!(AutoMode::from_custom_mode(0x0304_0000), Some(AutoMode::Loiter));
    /// assert_eq!(AutoMode::from_custom_mode(0x0000_0000), None);
    /// ```
    pub fn custom_mode(self) -> u32 {
        u32::from(MAIN_MODE_AUTO) << 16 | u32::from(self.sub_mode()) << 24
    }

    /// The AUTO mode a `custom_mode` says, if it is one of these.
    pub fn from_custom_mode(custom_mode: u32) -> Option<AutoMode> {
        if (custom_mode >> 16) & 0xff != u32::from(MAIN_MODE_AUTO) {
            return None;
        }
        [
            AutoMode::Takeoff,
            AutoMode::Loiter,
            AutoMode::Mission,
            AutoMode::Rtl,
            AutoMode::Land,
        ]
        .into_iter()
        .find(|m| u32::from(m.sub_mode()) == custom_mode >> 24)
    }
}
