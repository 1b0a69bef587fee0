//! Sans-IO MAVLink protocol machines (mission transfer, commands with
//! acknowledgement and retry).
