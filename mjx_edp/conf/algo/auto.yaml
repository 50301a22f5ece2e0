# edp_iql on ant_maze, edp_td3 on locomotion (the paper's choices)
name: auto
