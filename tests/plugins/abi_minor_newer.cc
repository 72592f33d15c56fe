// A plugin built against a newer ABI minor version than the server's: refused as well.
#include "omnid_plugin.h"

extern "C" OMNID_EXPORT const omnid_plugin* omnid_plugin_entry(void) {
  static const omnid_plugin plugin{
      OMNID_ABI_MAJOR, OMNID_ABI_MINOR + 1, OMNID_PLUGIN_EXPERT, "newer", "1.1", 1, nullptr,
      nullptr};
  return &plugin;
}
