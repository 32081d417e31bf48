"""The two bpy ends of the pipeline: reading inputs into arrays, writing arrays into an Action."""
