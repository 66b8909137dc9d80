#include <gtest/gtest.h>

#include "core/error.h"
#include "core/stats.h"

namespace mavis {
namespace {

TEST(Quantile, RanksOfASample) {
  const std::vector<double> v = {5, 1, 4, 2, 3};
  EXPECT_EQ(Quantile(v, 0.0), 1);
  EXPECT_EQ(Quantile(v, 0.5), 3);
  EXPECT_EQ(Quantile(v, 1.0), 5);
  EXPECT_EQ(Quantile(v, 0.74), 3);  // rank ⌊0.74·4⌋ = 2
  EXPECT_EQ(Quantile({}, 0.5), 0);
  EXPECT_THROW(Quantile(v, 1.5), InputError);
}

}  // namespace
}  // namespace mavis
