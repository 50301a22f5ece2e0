name: edp_td3
