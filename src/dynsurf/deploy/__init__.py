"""Deploying a character outside dynsurf: glTF/GLB export and the static web player."""
