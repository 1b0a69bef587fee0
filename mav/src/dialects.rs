//! CRC_EXTRA of the messages of other dialects (development, which PX4
//! sends, and ardupilotmega) that the common dialect does not have, so the
//! link layer can tell a CRC-valid frame it cannot decode from corrupt
//! bytes. Generated from the mavlink crate's message definitions (the
//! pymavlink CRC_EXTRA rule), ids not in common.xml and its includes.

/// `(message id, CRC_EXTRA)`, sorted by id.
const FOREIGN: &[(u32, u8)] = &[
    (150, 134),   // SENSOR_OFFSETS
    (151, 219),   // SET_MAG_OFFSETS
    (152, 208),   // MEMINFO
    (153, 188),   // AP_ADC
    (154, 84),    // DIGICAM_CONFIGURE
    (155, 22),    // DIGICAM_CONTROL
    (156, 19),    // MOUNT_CONFIGURE
    (157, 21),    // MOUNT_CONTROL
    (158, 134),   // MOUNT_STATUS
    (160, 78),    // FENCE_POINT
    (161, 68),    // FENCE_FETCH_POINT
    (163, 127),   // AHRS
    (164, 154),   // SIMSTATE
    (165, 21),    // HWSTATUS
    (166, 21),    // RADIO
    (167, 144),   // LIMITS_STATUS
    (168, 1),     // WIND
    (169, 234),   // DATA16
    (170, 73),    // DATA32
    (171, 181),   // DATA64
    (172, 22),    // DATA96
    (173, 83),    // RANGEFINDER
    (174, 167),   // AIRSPEED_AUTOCAL
    (175, 138),   // RALLY_POINT
    (176, 234),   // RALLY_FETCH_POINT
    (177, 240),   // COMPASSMOT_STATUS
    (178, 47),    // AHRS2
    (179, 189),   // CAMERA_STATUS
    (180, 52),    // CAMERA_FEEDBACK
    (181, 174),   // BATTERY2
    (182, 229),   // AHRS3
    (183, 85),    // AUTOPILOT_VERSION_REQUEST
    (184, 159),   // REMOTE_LOG_DATA_BLOCK
    (185, 186),   // REMOTE_LOG_BLOCK_STATUS
    (186, 72),    // LED_CONTROL
    (191, 92),    // MAG_CAL_PROGRESS
    (193, 71),    // EKF_STATUS_REPORT
    (194, 98),    // PID_TUNING
    (195, 120),   // DEEPSTALL
    (200, 134),   // GIMBAL_REPORT
    (201, 205),   // GIMBAL_CONTROL
    (214, 69),    // GIMBAL_TORQUE_CMD_REPORT
    (215, 101),   // GOPRO_HEARTBEAT
    (216, 50),    // GOPRO_GET_REQUEST
    (217, 202),   // GOPRO_GET_RESPONSE
    (218, 17),    // GOPRO_SET_REQUEST
    (219, 162),   // GOPRO_SET_RESPONSE
    (226, 207),   // RPM
    (292, 227),   // ESC_EEPROM
    (354, 210),   // SET_VELOCITY_LIMITS
    (355, 6),     // VELOCITY_LIMITS
    (369, 145),   // BATTERY_STATUS_V2
    (414, 109),   // GROUP_START
    (415, 161),   // GROUP_END
    (420, 20),    // RADIO_RC_CHANNELS
    (421, 149),   // RC_CHANNELS_OVERRIDE_V2
    (441, 169),   // GNSS_INTEGRITY
    (510, 245),   // TARGET_ABSOLUTE
    (511, 28),    // TARGET_RELATIVE
    (512, 21),    // CONTROL_STATUS
    (513, 99),    // RANGING_BEACON
    (514, 197),   // ESTIMATOR_SENSOR_FUSION_STATUS
    (515, 128),   // MANUAL_INPUT_STATUS
    (10001, 209), // UAVIONIX_ADSB_OUT_CFG
    (10002, 186), // UAVIONIX_ADSB_OUT_DYNAMIC
    (10003, 4),   // UAVIONIX_ADSB_TRANSCEIVER_HEALTH_REPORT
    (10004, 133), // UAVIONIX_ADSB_OUT_CFG_REGISTRATION
    (10005, 103), // UAVIONIX_ADSB_OUT_CFG_FLIGHTID
    (10006, 193), // UAVIONIX_ADSB_GET
    (10007, 71),  // UAVIONIX_ADSB_OUT_CONTROL
    (10008, 240), // UAVIONIX_ADSB_OUT_STATUS
    (10151, 195), // LOWEHEISER_GOV_EFI
    (11000, 134), // DEVICE_OP_READ
    (11001, 15),  // DEVICE_OP_READ_REPLY
    (11002, 234), // DEVICE_OP_WRITE
    (11003, 64),  // DEVICE_OP_WRITE_REPLY
    (11004, 11),  // SECURE_COMMAND
    (11005, 93),  // SECURE_COMMAND_REPLY
    (11010, 46),  // ADAP_TUNING
    (11011, 106), // VISION_POSITION_DELTA
    (11020, 205), // AOA_SSA
    (11030, 144), // ESC_TELEMETRY_1_TO_4
    (11031, 133), // ESC_TELEMETRY_5_TO_8
    (11032, 85),  // ESC_TELEMETRY_9_TO_12
    (11033, 195), // OSD_PARAM_CONFIG
    (11034, 79),  // OSD_PARAM_CONFIG_REPLY
    (11035, 128), // OSD_PARAM_SHOW_CONFIG
    (11036, 177), // OSD_PARAM_SHOW_CONFIG_REPLY
    (11037, 130), // OBSTACLE_DISTANCE_3D
    (11038, 47),  // WATER_DEPTH
    (11039, 142), // MCU_STATUS
    (11040, 132), // ESC_TELEMETRY_13_TO_16
    (11041, 208), // ESC_TELEMETRY_17_TO_20
    (11042, 201), // ESC_TELEMETRY_21_TO_24
    (11043, 193), // ESC_TELEMETRY_25_TO_28
    (11044, 189), // ESC_TELEMETRY_29_TO_32
    (11060, 162), // NAMED_VALUE_STRING
    (42000, 227), // ICAROUS_HEARTBEAT
    (42001, 239), // ICAROUS_KINEMATIC_BANDS
    (50001, 246), // CUBEPILOT_RAW_RC
    (50002, 181), // HERELINK_VIDEO_STREAM_INFORMATION
    (50003, 62),  // HERELINK_TELEM
    (50004, 240), // CUBEPILOT_FIRMWARE_UPDATE_START
    (50005, 152), // CUBEPILOT_FIRMWARE_UPDATE_RESP
    (52000, 13),  // AIRLINK_AUTH
    (52001, 239), // AIRLINK_AUTH_RESPONSE
];

/// The CRC_EXTRA of a message id no common-dialect decoder knows, if a
/// development or ardupilotmega message has that id.
///
/// ```
/// // MEMINFO (ardupilotmega) and HEARTBEAT (common).
/// assert_eq!(droneport_mav::dialects::foreign_extra_crc(152), Some(208));
/// assert_eq!(droneport_mav::dialects::foreign_extra_crc(0), None);
/// ```
pub fn foreign_extra_crc(id: u32) -> Option<u8> {
    FOREIGN
        .binary_search_by_key(&id, |&(i, _)| i)
        .ok()
        .map(|k| FOREIGN[k].1)
}

#[cfg(test)]
mod tests {
    #[test]
    fn table_is_sorted_and_disjoint_from_common() {
        use mavlink::Message;
        use mavlink::dialects::common::MavMessage;
        assert!(super::FOREIGN.windows(2).all(|w| w[0].0 < w[1].0));
        for &(id, _) in super::FOREIGN {
            assert_eq!(MavMessage::extra_crc(id), 0, "{id} is in common");
        }
    }
}
