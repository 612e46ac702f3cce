"""Files and pictures: frames (.npz) and diagnostics.csv, offscreen PNG rendering,
matplotlib plots, VTK for ParaView.  Imports nothing from the other layers."""
