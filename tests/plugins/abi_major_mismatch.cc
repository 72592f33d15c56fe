// A plugin built against a future ABI major version: the loader must refuse it.
#include "omnid_plugin.h"

extern "C" OMNID_EXPORT const omnid_plugin* omnid_plugin_entry(void) {
  static const omnid_plugin plugin{
      OMNID_ABI_MAJOR + 1, 0, OMNID_PLUGIN_EXPERT, "future", "9.0", 1, nullptr, nullptr};
  return &plugin;
}
