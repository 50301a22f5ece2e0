name: edp_crr
