// Stage types for engine tests: "write" joins its "text" parameter, its inputs' out.txt and
// its files into out.txt. Every test stage counts its runs in g_stage_runs.
#pragma once

#include <atomic>
#include <string>

#include "core/fs.h"
#include "pipeline/stage.h"

namespace mavis::test {

inline std::atomic<int> g_stage_runs{0};

// `code` stands for the identity of the code behind `name`: re-registering with another one is
// what a rebuild with changed sources does.
inline void RegisterWriteStage(const std::string& name = "write", const std::string& code = "") {
  RegisterStageType({name, 1, [](const StageContext& ctx) {
                       ++g_stage_runs;
                       std::string text = ctx.params.value("text", "");
                       for (const auto& [name, dir] : ctx.inputs) text.append("+").append(ReadTextFile(dir / "out.txt"));
                       for (const auto& [name, file] : ctx.files) text.append("+").append(ReadTextFile(file));
                       WriteFileAtomic(ctx.out_dir / "out.txt", text);
                       return nlohmann::json{{"length", text.size()}};
                     },
                     code});
}

}  // namespace mavis::test
