# NIQE, sharpness and triage. The default NIQE model (models/mavis_default.yml, fitted by
# scripts/fit-default-niqe-model) is compiled into the library as a string.
# NIQE models are OpenCV YAML, read with yaml-cpp (OpenCV's reader hangs on some corrupt files).
mavis_library(quality DEPS mavis_datasets mavis_core opencv_imgproc PRIVATE_DEPS yaml-cpp)

set(MAVIS_NIQE_DEFAULT_MODEL ${CMAKE_CURRENT_SOURCE_DIR}/models/mavis_default.yml)
set(MAVIS_NIQE_DEFAULT_CC ${CMAKE_CURRENT_BINARY_DIR}/niqe_default_model.cc)
set(MAVIS_NIQE_EMBED_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/models/embed.cmake)
# A checkout without the model still builds; DefaultNiqeModel() then says how to make it.
if(EXISTS ${MAVIS_NIQE_DEFAULT_MODEL})
  list(APPEND MAVIS_NIQE_EMBED_DEPENDS ${MAVIS_NIQE_DEFAULT_MODEL})
endif()
add_custom_command(
  OUTPUT ${MAVIS_NIQE_DEFAULT_CC}
  COMMAND ${CMAKE_COMMAND} -DIN=${MAVIS_NIQE_DEFAULT_MODEL} -DOUT=${MAVIS_NIQE_DEFAULT_CC}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/models/embed.cmake
  DEPENDS ${MAVIS_NIQE_EMBED_DEPENDS}
  COMMENT "Embedding the default NIQE model")
target_sources(mavis_quality PRIVATE ${MAVIS_NIQE_DEFAULT_CC})
# No FMA contraction in NIQE: in flat regions the score depends on the sign of round-off, and
# plain multiply-add keeps it the same on every -march (and closest to MATLAB, docs/quality.md).
# -fno-math-errno lets sqrt vectorise (it is correctly rounded either way).
set_source_files_properties(niqe.cc PROPERTIES COMPILE_OPTIONS "-ffp-contract=off;-fno-math-errno")
