# cmake -DIN=model.yml -DOUT=file.cc -P embed.cmake: the model text as a C++ string constant
# (empty when the file does not exist yet).
set(MODEL_TEXT "")
if(EXISTS ${IN})
  file(READ ${IN} MODEL_TEXT)
endif()
file(WRITE ${OUT}.tmp "// Generated from ${IN} by quality/models/embed.cmake; do not edit.\n"
  "namespace mavis {\nextern const char kDefaultNiqeModelYaml[];\n"
  "const char kDefaultNiqeModelYaml[] = R\"mavis_yml(${MODEL_TEXT})mavis_yml\";\n}  // namespace mavis\n")
file(RENAME ${OUT}.tmp ${OUT})
