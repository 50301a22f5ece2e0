# @package _global_
env:
  name: ant_maze
dataset: antmaze-umaze
# the maze follows the dataset: dataset=antmaze-large-play
