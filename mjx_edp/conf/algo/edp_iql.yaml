name: edp_iql
