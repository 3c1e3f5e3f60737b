"""The development kit shared by the tests, the benchmarks and the batch bake (never in the
extension zip): loading the add-on the way Blender loads an extension, the sample scene and
characters, the suite paths, read-back, the quality goals, the shot review's measures and
preview rendering. Importing the package imports nothing (devkit.harness imports bpy)."""
