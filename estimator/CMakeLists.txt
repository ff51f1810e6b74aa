# Pure compute: Eigen, Embree, TBB (and spdlog for its named loggers).
umbra_library(umbra_estimator
  SRCS equirect.cc scene.cc embree_scene.cc transport.cc transport_geometry.cc transport_reference.cc regularizer.cc model.cc progress.cc metrics.cc
       environment.cc path_tracer.cc sensor.cc detector.cc solvers.cc fixed16.cc event_tracker.cc nelder_mead.cc pose_fit.cc
       pixel_noise.cc robust.cc null_calibration.cc residual_test.cc neighbourhood.cc albedo.cc batched_product.cc bf16_matrix.cc
       near_field.cc
  DEPS Eigen3::Eigen embree TBB::tbb spdlog::spdlog)
# One FMA per multiply-add in the reproducible product, in every block shape
# (the project builds in ISO mode, where GCC contracts nothing); -O3 keeps
# the register block's accumulators in registers. -Wno-psabi: in a portable
# build GCC warns that its 64-byte vector type is returned differently without
# AVX-512; every such function is internal to the file, so no ABI is crossed.
set_source_files_properties(batched_product.cc PROPERTIES COMPILE_OPTIONS "-ffp-contract=fast;-O3;-Wno-psabi")
# The same ABI note for bf16_matrix.cc's 32-byte vectors without AVX.
set_source_files_properties(bf16_matrix.cc PROPERTIES COMPILE_OPTIONS "-Wno-psabi")
