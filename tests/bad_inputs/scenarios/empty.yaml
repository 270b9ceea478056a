# REJECT: empty file
# expect: line=1 field=(top level)
