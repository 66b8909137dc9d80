# Google Benchmark kernels: one executable per module, added as modules land.
