#!/usr/bin/env bash
# The main job. Until training lands it flies the scripted reference policy through the train and
# rearranged layouts and prints the flight tables. Extra arguments go to the recipe.
source "$(dirname "${BASH_SOURCE[0]}")/_venv.sh"
python recipes/fly_reference.py "$@"
